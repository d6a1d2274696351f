"""The radar's parameters: the sensor models of the three datasets, their calibrations and the
ranges domain randomisation draws from.

Apart from the simulator's kernels (`radar`), so that what only reads a model (the writers, the
main process of `simulate`) does not import numba.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class RadarModel:
    azimuths: int = 400
    range_resolution: float = 0.0595
    bins: int = 3360
    sub_rays: int = 5
    beam_fwhm_deg: float = 1.8
    elevation_deg: tuple[float, float] = (-6.0, 4.0)  # vertical fan below/above the horizon
    sidelobe_db: float = -85.0  # near sidelobes, relative to the main lobe
    gain_db: float = 112.0  # overall receiver gain, calibrated against real scans
    range_exponent: float = 3.8  # power ~ r^-alpha
    noise_amplitude: float = 2.0  # receiver noise, Rayleigh scale in amplitude units
    psf_bins: float = 2.5  # range point-spread, Gaussian sigma in bins
    shoulder_db: float = -20.0
    diffuse_exponent: float = 3.0  # rough-surface backscatter ~ cos^k of the incidence angle
    shoulder_bins: float = 7.0
    tail_db: float = -90.0  # weak trailing returns behind every surface
    tail_m: float = 1.5
    vegetation_tail_m: float = 2.0  # volume scattering depth of canopies and hedges
    saturation_db: float = 136.0  # the real sensor's codes stop near here
    clutter_db: float = 3.0  # diffuse ground clutter level at clutter_range
    clutter_range: float = 15.0
    clutter_exponent: float = 1.0
    clutter_sigma_db: float = 8.0  # log-normal clutter texture spread
    ghost_db: float = -35.0
    facet_sigma_db: float = 8.0  # spread of radar cross-section between facets (corners, windows)
    streak_probability: float = 0.2  # chance of a random interference streak per sweep
    streak_margin_db: float = 6.0  # echoes this close to saturation start a streak
    streak_db: float = 62.0  # streak level at its weakest
    skirt_db: float | None = None  # range skirt level per echo, relative to it (None: none)
    skirt_m: float = 30.0  # decay length of the range skirt either side of an echo
    skirt_full_range: float = 50.0  # nearer echoes' skirts are weaker, by (r / this)^2
    max_hits: int = 32
    echo_range: float | None = None  # echoes simulated to here; beyond, receiver noise only

    @property
    def max_range(self) -> float:
        return self.bins * self.range_resolution


# Domain randomisation (simulation.radar_randomise): each session draws these parameters
# uniformly from [low, high], so that a model trained on many sessions has met a spread of
# radars. The defaults above sit inside every range; the ranges reach towards what the real
# scans show beside today's model (docs/benchmarks.md, cross-modal realism): returns spread
# wider in azimuth and range, more clutter, more streaks, stronger sidelobes, and gain that
# varies from sweep to sweep.
RANDOMISED_RANGES: dict[str, tuple[float, float]] = {
    "beam_fwhm_deg": (1.5, 3.5),
    "psf_bins": (2.0, 5.0),
    "sidelobe_db": (-85.0, -65.0),
    "gain_db": (109.0, 116.0),
    "clutter_db": (0.0, 12.0),
    "facet_sigma_db": (6.0, 12.0),
    "streak_probability": (0.1, 0.8),
    "tail_db": (-90.0, -75.0),
}


def randomised(model: RadarModel, rng: np.random.Generator) -> RadarModel:
    """`model` with each of RANDOMISED_RANGES drawn uniformly by `rng`."""
    drawn = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in RANDOMISED_RANGES.items()}
    return replace(model, **drawn)


# The cross-modal calibration (issue 12; docs/benchmarks.md has the measurements): what the 11
# real Navtech scans show beside the original model simulated at their own poses in the real
# Oxford map (`simulate --compare-real ... --map`).
# - A range skirt: the weakest far bins of a real azimuth (20th percentile over 40-80 m) rise
#   with that azimuth's strong echoes (correlation 0.57 with its 40th-strongest bin): ~67 lifted
#   azimuths a sweep, most 1-3 wide, a median 17 codes above a floor of 9. The original model's
#   far field was receiver noise, so its scan contexts were about half as bright as the real.
#   Phase noise spread over the range spectrum does this, weakened for near echoes (see
#   RadarSimulator). With it: 79 lifted azimuths a sweep (original 14), a floor of 12.
# - Saturation streaks: the original model's rule lit fewer, stronger ones (median 53 codes above
#   the floor), which set the brightest cells of many scan contexts in empty space. Here they
#   start only within 3 dB of saturation, and 17 dB weaker.
# - Multipath ghosts 5 dB weaker: they land where the lidar has nothing (without any ghosts, the
#   share of bright cells near lidar occupancy rose from 0.58 to 0.72; real scans: 0.84).
# - Gain 1 dB up, which keeps the intensity bands' 99th percentile (docs/benchmarks.md) inside
#   them with the streaks weaker.
RADAR_CALIBRATIONS: dict[str, dict[str, float]] = {
    "original": {},
    "calibrated": {
        "skirt_db": -80.0,
        "skirt_m": 30.0,
        "streak_db": 45.0,
        "streak_margin_db": 3.0,
        "ghost_db": -40.0,
        "gain_db": 113.0,
    },
}


# A radar no training meets (simulation.radar_model=stress): the calibrated model with each of
# RANDOMISED_RANGES half its width beyond the end the ranges reach towards the real scans (the
# upper one: wider returns, more clutter and streaks, stronger sidelobes and tails), the gain,
# which has no such end, at its middle. Queries rendered with it test what simulation can test of
# a model's transfer: how it holds up on a radar unlike every radar it was trained on.
STRESS_TOWARDS_REAL = 0.5  # of each range's width, beyond its upper end
STRESS_RADAR: dict[str, float] = {
    k: (lo + hi) / 2 if k == "gain_db" else hi + STRESS_TOWARDS_REAL * (hi - lo)
    for k, (lo, hi) in RANDOMISED_RANGES.items()
}
STRESS_RADAR["streak_probability"] = min(STRESS_RADAR["streak_probability"], 1.0)
RADAR_CALIBRATIONS["stress"] = {**RADAR_CALIBRATIONS["calibrated"], **STRESS_RADAR}


def calibrated(model: RadarModel, calibration: str) -> RadarModel:
    """`model` with one of RADAR_CALIBRATIONS applied."""
    try:
        return replace(model, **RADAR_CALIBRATIONS[calibration])
    except KeyError:
        raise ValueError(
            f"unknown radar model {calibration!r}; choose from {sorted(RADAR_CALIBRATIONS)}"
        ) from None


OXFORD_RADAR_MODEL = RadarModel(range_resolution=0.0438, bins=3768)
MULRAN_RADAR_MODEL = RadarModel()
BOREAS_RADAR_MODEL = RadarModel(range_resolution=0.0596, bins=3360)  # CIR204-H before 2021-09-21
