"""A Navtech CTS350-X-like FMCW radar: power in every range bin from every surface on the beam.

Signal chain per sweep (all in linear power, then quantised like the real sensor):
1. sub-rays (several per azimuth) cast against the world; every surface along a ray returns
   power, weakened by the two-way transmission of the surfaces in front of it, so radar sees
   through vegetation and fences and returns from behind first surfaces;
2. a Gaussian azimuth beam (~1.8 deg) plus near sidelobes spreads each return over its
   neighbouring azimuths;
3. range blur and volume-scattering tails (long for vegetation), range attenuation r^-alpha;
4. multipath ghosts behind strong reflectors, ground/diffuse clutter, near-range leakage,
   occasional saturation streaks across a whole azimuth, and (calibrated model) a range skirt:
   each azimuth's echoes leak over all its range bins, falling off slowly away from them;
5. speckle (exponential), receiver noise, then code = floor(20 log10 n + 0.3) of the integer
   amplitude n, uint8: exactly the sparse low codes of the real scans (0, 6, 9, 12, 14, 15, 17;
   never 1-5, 7, 8, 10, 11, 13, 16).
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.special import ndtri

from radar2lidar.simulation.gaussian import gaussian_filter1d
from radar2lidar.simulation.radar_model import RadarModel
from radar2lidar.simulation.raycast import cast
from radar2lidar.simulation.world import World, material_table

CODE_OFFSET = 0.3  # reproduces which low codes real Navtech scans use and which they skip
SKIRT_BLOCK_SHIFT = 4  # the range skirt is computed on blocks of 16 bins


def facet_brightness(a: np.ndarray, b: np.ndarray, sigma_db: float) -> np.ndarray:
    """A fixed log-normal RCS factor per segment (a[k], b[k]), hashed from its position.

    Real scenes mix corner reflectors and dull facets; keying the factor to the segment's place
    (not to a random draw) keeps a facet equally bright in every frame and every session, and
    lets a sweep hash only the segments it hit.
    """
    mid = np.round((a + b) * 2.0)  # half-metre grid, both endpoints summed
    h = np.sin(mid[:, 0] * 12.9898 + mid[:, 1] * 78.233) * 43758.5453
    u = np.clip(h - np.floor(h), 1e-6, 1 - 1e-6)
    return (10 ** (ndtri(u) * sigma_db / 10)).astype(np.float32)


def _codes(power: np.ndarray) -> np.ndarray:
    """Power -> the sensor's uint8 codes (numpy twin of the compiled kernel's last step)."""
    amp = np.floor(np.sqrt(np.maximum(power, 0.0)))
    code = np.floor(20.0 * np.log10(np.maximum(amp, 1.0)) + CODE_OFFSET)
    return np.where(amp < 2, 0, np.minimum(code, 255)).astype(np.uint8)


class RadarSimulator:
    """Holds noise pools and lookup tables so each sweep costs only its own geometry."""

    def __init__(self, model: RadarModel, seed: int) -> None:
        self.m = model
        self.rng = np.random.default_rng([seed, 7200])
        shape = (model.azimuths, model.bins)
        self._speckle = self.rng.standard_exponential(shape, dtype=np.float32)
        self._noise = self.rng.standard_exponential(shape, dtype=np.float32)
        tex = gaussian_filter1d(self.rng.normal(0.0, 1.0, shape), 2.0, axis=1)
        tex = np.exp(tex / tex.std() * model.clutter_sigma_db * np.log(10) / 10)
        self._texture = tex.astype(np.float32)
        r = (np.arange(model.bins, dtype=np.float64) + 0.5) * model.range_resolution
        self.r = r
        ramp = np.clip((r - 3.0) / 6.0, 0, 1)  # the fan beam reaches the ground beyond ~5 m
        clutter = 10 ** (model.clutter_db / 10) * (np.maximum(r, 1.0) / model.clutter_range) ** (
            -model.clutter_exponent
        )
        self._clutter = (clutter * ramp).astype(np.float32)
        leak = 10 ** (4.0 - 2.0 * r)  # the antenna's own leakage in the first metres
        self._leak = leak.astype(np.float32)
        self._facet_table: tuple[World, np.ndarray] | None = None
        self._refl = material_table("radar_reflectivity")
        self._trans = material_table("radar_transmission")
        self._spec = material_table("radar_specular")
        self._spec_gain = material_table("radar_specular_gain")
        self._opacity = 1 - self._trans  # float32, as the per-surface arithmetic had it
        self._is_volume = material_table("radar_volume") > 1.0
        self._offsets = np.arange(-5, 6)
        # Range response: a sharp core plus broad shoulders (window leakage), so strong echoes
        # stay bright over tens of centimetres, as the real scans' peaks do.
        half = int(np.ceil(3 * max(model.psf_bins, model.shoulder_bins)))
        x = np.arange(-half, half + 1)
        psf = np.exp(-0.5 * (x / model.psf_bins) ** 2)
        psf += 10 ** (model.shoulder_db / 10) * np.exp(-0.5 * (x / model.shoulder_bins) ** 2)
        self._psf = (psf / np.exp(-0.5 * (x / model.psf_bins) ** 2).sum()).astype(np.float32)
        self._streak_profile = ((1 + r / 30.0) ** -1.5).astype(np.float32)
        self._top = np.uint8(min(model.saturation_db, 255))  # the highest code the sensor gives
        noise_codes = _codes(self._noise * 2 * model.noise_amplitude**2)
        self._noise_codes = np.minimum(noise_codes, self._top)
        # The range skirt of an echo is its phase noise leaking over the range spectrum. The
        # transmit and receive chirps share that noise, so it cancels for short delays: the
        # skirt grows as range squared (the range-correlation effect), up to skirt_full_range.
        skirt = 0.0 if model.skirt_db is None else 10 ** (model.skirt_db / 10)
        near = np.minimum((r / model.skirt_full_range) ** 2, 1.0)
        self._skirt_weight = (skirt * near).astype(np.float32)

    def sweep(self, world: World, xy: tuple[float, float], yaw: float, height: float) -> np.ndarray:
        """One sweep as uint8 [azimuths, bins]; row j is azimuth j of a clockwise turn from +x."""
        m, rng = self.m, self.rng
        n_echo = (
            m.bins if m.echo_range is None else min(m.bins, int(m.echo_range / m.range_resolution))
        )
        # The stages draw from the one generator in this order; reordering them changes sweeps.
        r, p, volume = self._returns(world, xy, yaw, height, n_echo * m.range_resolution)
        profile = self._deposit_with_ghosts(r, p, volume, n_echo)
        az_gain = np.exp(gaussian_filter1d(rng.normal(0, 0.6, m.azimuths), 4, mode="wrap"))
        offs = rng.integers(0, 1 << 30, 6)
        streak = self._streaks(_peak_echoes(profile[0], profile[1]))
        out = np.empty((m.azimuths, m.bins), np.uint8)
        self._compose_sweep(profile, az_gain, streak, offs, out)
        if n_echo < m.bins:
            self._extend_beyond_echoes(out, n_echo, streak, offs)
        return out

    def _returns(
        self, world: World, xy: tuple[float, float], yaw: float, height: float, echo_range: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Range, power and volume flag of every surface on every sub-ray, [rays, max_hits].

        Every surface on a ray returns power, weakened by the two-way transmission of those in
        front of it, so radar sees through vegetation and fences. Empty hits have power 0.
        """
        m = self.m
        if len(world) == 0:  # the compiled visibility below reads segment 0 of every empty slot
            raise ValueError("the radar's world has no surfaces")
        n_rays = m.azimuths * m.sub_rays
        hits = cast(world, xy, yaw, n_rays, echo_range, max_hits=m.max_hits, thin=True)
        seg = np.maximum(hits.segment, 0)
        r, vis, t_before, volume = _visibility(
            hits.valid, seg, hits.range, hits.cover, world.material, world.z0, world.z1,
            self._opacity, self._is_volume, height,
            np.tan(np.deg2rad(m.elevation_deg[0])), np.tan(np.deg2rad(m.elevation_deg[1])),
        )  # fmt: skip
        # Lambertian roughness plus a specular lobe: flat walls flare face-on, go dark edge-on.
        # Only the surfaces the beam sees are computed (a few of the max_hits slots of a ray).
        on = vis > 0
        hit = seg[on]
        ci, on_mat = hits.cos_incidence[on].astype(np.float64), world.material[hit]
        inc = (
            self._refl[on_mat] * ci**m.diffuse_exponent
            + self._spec_gain[on_mat] * ci ** (self._spec[on_mat])
        )
        bright = self._facets(world, hit)
        p = np.zeros(seg.shape)
        p[on] = bright * inc * np.sqrt(vis[on]) * t_before[on] ** 2 * r[on] ** (-m.range_exponent)
        p *= self.rng.lognormal(0.0, 0.5, p.shape)  # aspect-dependent RCS fluctuation
        return r, p, volume

    def _facets(self, world: World, hit: np.ndarray) -> np.ndarray:
        """facet_brightness of the segments `hit`, looked up in a table of the static world's
        (made once a session) and computed for the rest (the moving actors)."""
        base = world.base
        if self._facet_table is None or self._facet_table[0] is not base:
            self._facet_table = (base, facet_brightness(base.a, base.b, self.m.facet_sigma_db))
        table = self._facet_table[1]
        static = hit < len(base)
        bright = np.empty(len(hit), np.float32)
        bright[static] = table[hit[static]]
        moving = hit[~static]
        bright[~static] = facet_brightness(world.a[moving], world.b[moving], self.m.facet_sigma_db)
        return bright

    def _deposit_with_ghosts(
        self, r: np.ndarray, p: np.ndarray, volume: np.ndarray, n_echo: int
    ) -> np.ndarray:
        """The returns plus their multipath ghosts spread by the beam into [2, azimuths, bins]
        (surface, volume): the strongest returns come back again, later, along the same beam."""
        m, rng = self.m, self.rng
        echo_range = n_echo * m.range_resolution
        strong = p > np.quantile(p[p > 0], 0.99) if (p > 0).any() else p > 0
        ghost_r = r * np.where(rng.random(p.shape) < 0.5, 2.0, 1.0) + rng.uniform(2, 12, p.shape)
        ghost_p = p * 10 ** (m.ghost_db / 10) * rng.uniform(0.3, 1.0, p.shape)
        ray_idx = np.broadcast_to(np.arange(p.shape[0])[:, None], p.shape)
        sel = p > 0
        gsel = strong & (ghost_r < echo_range)
        rays = np.concatenate([ray_idx[sel], ray_idx[gsel]])
        rr = np.concatenate([r[sel], ghost_r[gsel]])
        pp = np.concatenate([p[sel], ghost_p[gsel]])
        vv = np.concatenate([volume[sel], np.zeros(int(gsel.sum()), bool)])
        return self._beam_deposit(rays, rr, pp, vv, n_echo)

    def _streaks(self, peak: np.ndarray) -> np.ndarray:
        """Streak power per azimuth: a very strong echo overdrives the receiver for its whole
        azimuth (and its neighbours); rarer random streaks stand in for interference. `peak`:
        each azimuth's strongest echo before the point-spread."""
        m, rng = self.m, self.rng
        n_az = m.azimuths
        peak_db = 10 * np.log10(peak * 10 ** (m.gain_db / 10) * self._psf.max() + 1e-30)
        over = np.clip(peak_db - m.saturation_db + m.streak_margin_db, 0, None)
        streak = np.convolve(
            np.concatenate([over[-2:], over, over[:2]]), [0.3, 0.7, 1, 0.7, 0.3], "valid"
        )
        # capped far above saturation: the output clips there anyway, and float32 must not overflow
        streak_db = np.minimum(m.streak_db + 2 * streak, m.saturation_db + 60.0)
        streak = np.where(streak > 0, 10 ** (streak_db / 10), 0.0)
        if rng.random() < m.streak_probability:
            streak[rng.integers(0, n_az, rng.integers(1, 3))] += 10 ** rng.uniform(5.0, 7.0)
        return streak

    def _compose_sweep(
        self,
        profile: np.ndarray,
        az_gain: np.ndarray,
        streak: np.ndarray,
        offs: np.ndarray,
        out: np.ndarray,
    ) -> None:
        """uint8 codes of the echo bins into out[:, :echo bins]: blur, tails, clutter, leakage,
        streaks and noise."""
        m = self.m
        _compose(
            profile[0],
            profile[1],
            np.float32(10 ** (m.gain_db / 10)),
            np.float32(10 ** (m.tail_db / 10)),
            np.float32(np.exp(-m.range_resolution / m.tail_m)),
            np.float32(np.exp(-m.range_resolution / m.vegetation_tail_m)),
            self._psf,
            self._texture,
            self._clutter,
            az_gain.astype(np.float32),
            self._leak,
            streak.astype(np.float32),
            self._streak_profile,
            self._speckle,
            self._noise,
            offs,
            np.float32(2 * m.noise_amplitude**2),
            self._skirt_weight,
            np.float32(np.exp(-m.range_resolution / m.skirt_m)),
            self._top,
            out,
        )

    def _extend_beyond_echoes(
        self, full: np.ndarray, n_echo: int, streak: np.ndarray, offs: np.ndarray
    ) -> None:
        """The bins of `full` beyond its first `n_echo`: pooled noise codes and any streaks
        (cheap, and it keeps far bins looking like the real sensor's)."""
        m = self.m
        n_az = full.shape[0]
        rows = (np.arange(n_az) + offs[4]) % n_az
        full[:, n_echo:] = self._noise_codes[rows, n_echo:]
        lit = np.nonzero(streak)[0]
        p = streak[lit, None] * self._streak_profile[n_echo:] * self._speckle[lit, n_echo:]
        p = p + self._noise[lit, n_echo:] * 2 * m.noise_amplitude**2
        full[lit, n_echo:] = np.minimum(_codes(p), self._top)

    def _beam_deposit(
        self, rays: np.ndarray, r: np.ndarray, p: np.ndarray, volume: np.ndarray, n_bins: int
    ) -> np.ndarray:
        """Spread sub-ray returns over azimuths by the beam pattern into [2, azimuths, bins]."""
        m = self.m
        return _deposit(
            rays.astype(np.int64),
            r,
            p,
            volume,
            m.azimuths,
            m.sub_rays,
            n_bins,
            m.range_resolution,
            np.deg2rad(m.beam_fwhm_deg),
            10 ** (m.sidelobe_db / 10),
            1.0 / self._norm(),
            len(self._offsets) // 2,
        )

    def _norm(self) -> float:
        m = self.m
        d = np.arange(-10 * m.sub_rays, 10 * m.sub_rays + 1) * 2 * np.pi / (m.azimuths * m.sub_rays)
        return float(np.exp(-4 * np.log(2) * (d / np.deg2rad(m.beam_fwhm_deg)) ** 2).sum())


@numba.njit(cache=True, nogil=True)
def _deposit(rays, r, p, volume, n_az, k, n_bins, res, fwhm, side, norm, half):  # pragma: no cover
    out = np.zeros((2, n_az, n_bins), np.float32)
    step = 2.0 * np.pi / n_az
    c = 4.0 * np.log(2.0) / (fwhm * fwhm)
    side_scale = np.deg2rad(3.0)
    weights = np.empty(2 * half + 1, np.float64)
    ray = -1
    jc = 0
    for h in range(rays.shape[0]):
        if rays[h] != ray:  # a sub-ray's beam pattern, kept for its next hits (rays come sorted)
            ray = rays[h]
            phi = ray * (2.0 * np.pi / (n_az * k))  # CCW angle of the sub-ray
            jc = int(np.floor(-phi / step + 0.5))  # azimuth j (clockwise) points at -2 pi j / n_az
            d0 = phi + jc * step  # within half an azimuth step of 0 by the choice of jc
            for o in range(-half, half + 1):
                d = d0 + o * step
                if -2 <= o <= 2:
                    w = max(np.exp(-c * d * d), side * np.exp(-abs(d) / side_scale))
                else:
                    w = side * np.exp(-abs(d) / side_scale)
                weights[o + half] = w * norm
        b = int(r[h] / res)
        if b >= n_bins:
            continue
        ch = 1 if volume[h] else 0
        for o in range(-half, half + 1):
            out[ch, (jc + o) % n_az, b] += weights[o + half] * p[h]
    return out


def visibility_reference(
    valid, seg, ranges, cover, material, z0, z1, opacity, is_volume, height, tan_lo, tan_hi
):
    """numpy twin of `_visibility`, the reference it is tested against."""
    r = np.where(valid, ranges, 1.0).astype(np.float64)
    mat = material[seg]
    lo, hi = height + r * tan_lo, height + r * tan_hi
    overlap = np.minimum(z1[seg], hi) - np.maximum(z0[seg], lo)
    vis = np.clip(overlap / (hi - lo), 0, 1) * valid * cover
    t_one = 1 - vis * opacity[mat]
    t_before = np.cumprod(np.concatenate([np.ones((len(r), 1)), t_one[:, :-1]], axis=1), axis=1)
    return r, vis, t_before, is_volume[mat]


@numba.njit(cache=True, nogil=True)
def _visibility(
    valid, seg, ranges, cover, material, z0, z1, opacity, is_volume, height, tan_lo, tan_hi
):  # pragma: no cover
    """Per hit slot [rays, hits]: range (1 where empty), the share of the elevation fan the
    surface fills, the two-way transmission of the surfaces in front of it, and whether it
    scatters from its volume."""
    n_rays, n_hits = seg.shape
    r = np.empty((n_rays, n_hits), np.float64)
    vis = np.empty((n_rays, n_hits), np.float64)
    t_before = np.empty((n_rays, n_hits), np.float64)
    volume = np.empty((n_rays, n_hits), np.bool_)
    for k in range(n_rays):
        t = 1.0
        for i in range(n_hits):
            s = seg[k, i]
            mat = material[s]
            rr = np.float64(ranges[k, i]) if valid[k, i] else 1.0
            lo = height + rr * tan_lo
            hi = height + rr * tan_hi
            overlap = min(np.float64(z1[s]), hi) - max(np.float64(z0[s]), lo)
            v = min(max(overlap / (hi - lo), 0.0), 1.0)
            v = v * (1.0 if valid[k, i] else 0.0) * np.float64(cover[k, i])
            r[k, i], vis[k, i], t_before[k, i], volume[k, i] = rr, v, t, is_volume[mat]
            t = t * (1 - v * opacity[mat])
    return r, vis, t_before, volume


@numba.njit(cache=True, nogil=True)
def _peak_echoes(surface, volume):  # pragma: no cover
    """max over bins of surface + volume, per azimuth (float32, as their sum would be)."""
    peak = np.zeros(surface.shape[0], np.float32)
    for j in range(surface.shape[0]):
        best = surface[j, 0] + volume[j, 0]
        for b in range(1, surface.shape[1]):
            best = max(best, surface[j, b] + volume[j, b])
        peak[j] = best
    return peak


@numba.njit(cache=True, nogil=True)
def _turned(values, shift):  # pragma: no cover
    """values[(b + shift) % n] for every b, as a new contiguous array."""
    n = values.shape[0]
    out = np.empty(n, values.dtype)
    out[: n - shift] = values[shift:]
    out[n - shift :] = values[:shift]
    return out


@numba.njit(cache=True, nogil=True, parallel=True)
def _compose(
    surface,
    volume,
    gain,
    tail_gain,
    a_tail,
    a_veg,
    psf,
    texture,
    clutter,
    az_gain,
    leak,
    streak,
    streak_profile,
    speckle,
    noise,
    offs,
    noise_power,
    skirt_weight,
    a_skirt,
    top,
    out,
):  # pragma: no cover
    """Range blur and tails, skirt, clutter, leakage, streaks, speckle, noise and quantisation
    (codes at most `top`), fused, into out[:, :bins].

    The point-spread is scattered from the few non-empty bins instead of gathered everywhere. The
    skirt (a two-sided exponential over range of the azimuth's echoes) is two recursive passes
    over blocks of 2^SKIRT_BLOCK_SHIFT bins (0.7-1 m), constant within a block.
    """
    n_az, n_bins = surface.shape
    pa = texture.shape[0]
    n_blocks = (n_bins >> SKIRT_BLOCK_SHIFT) + 1
    skirt_on = skirt_weight[-1] > 0
    a_block = a_skirt ** (1 << SKIRT_BLOCK_SHIFT)
    half = psf.shape[0] // 2
    floor = 2.0 / gain  # after the point-spread (peak ~0.16) this stays below 0.5 power units
    lut = np.empty(4096, np.uint8)  # codes of small integer amplitudes
    lut[0] = 0
    for n in range(1, 4096):
        lut[n] = min(np.uint8(np.floor(20.0 * np.log10(n) + CODE_OFFSET)), top)
    for j in numba.prange(n_az):
        # the row with room for the point-spread's overhang either side (discarded), so the
        # scatter below needs no clipping
        padded = np.zeros(n_bins + 2 * half, np.float64)
        row = padded[half : half + n_bins]
        amp = np.empty(n_bins, np.float64)
        blocks = np.empty(n_blocks, np.float64)
        # the pooled rows this azimuth reads, turned by the sweep's offsets: contiguous, so the
        # last passes below compile to vector code
        tex = _turned(texture[(j + offs[0]) % pa, :n_bins], offs[1] % n_bins)
        spk = _turned(speckle[(j + offs[2]) % pa, :n_bins], offs[3] % n_bins)
        nse = _turned(noise[(j + offs[4]) % pa, :n_bins], offs[5] % n_bins)
        yt = 0.0
        yv = 0.0
        for k in range(n_blocks):
            block = 0.0  # summed in a register, not through memory
            for b in range(k << SKIRT_BLOCK_SHIFT, min(n_bins, (k + 1) << SKIRT_BLOCK_SHIFT)):
                x = surface[j, b]
                yt = a_tail * yt + (1 - a_tail) * x
                yv = a_veg * yv + (1 - a_veg) * volume[j, b]
                row[b] = yv + tail_gain * yt
                block += skirt_weight[b] * (x + volume[j, b])
            blocks[k] = block
        if skirt_on:  # the skirt is smooth: a two-sided exponential over blocks of bins
            ahead = 0.0
            for k in range(n_blocks):
                ahead = a_block * ahead + blocks[k]
                blocks[k] = ahead
            behind = 0.0
            for k in range(n_blocks - 1, -1, -1):
                echo = blocks[k] - (a_block * blocks[k - 1] if k > 0 else 0.0)
                blocks[k] += behind
                behind = a_block * (behind + echo)
        for b in range(n_bins):
            x = surface[j, b]
            if x > floor:  # deposits too weak to reach one amplitude unit are skipped
                for t in range(psf.shape[0]):
                    padded[b + t] += psf[t] * x
        for k in range(n_blocks):
            for b in range(k << SKIRT_BLOCK_SHIFT, min(n_bins, (k + 1) << SKIRT_BLOCK_SHIFT)):
                row[b] += blocks[k]
        azg = az_gain[j]
        st = streak[j]
        for b in range(n_bins):
            p = row[b] * gain + tex[b] * clutter[b] * azg + leak[b] + st * streak_profile[b]
            p = p * spk[b] + nse[b] * noise_power
            row[b] = p
            amp[b] = np.sqrt(p)
        for b in range(n_bins):
            if row[b] < 16_000_000.0:
                out[j, b] = lut[int(amp[b])]
            else:
                v = np.floor(20.0 * np.log10(np.floor(amp[b])) + CODE_OFFSET)
                out[j, b] = top if v > top else np.uint8(v)
