import pytest

from radar2lidar.config import Radar2LidarConfig, load_config
from radar2lidar.errors import ConfigError


def test_presets_differ_where_cpu_needs_it():
    paper, cpu = load_config("paper"), load_config("cpu")
    assert paper.model.base_channels == 64 and cpu.model.base_channels < 64
    assert paper.representation == cpu.representation


def test_precedence_yaml_env_cli(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("training:\n  epochs: 2\n  margin: 0.5\n")
    env = {"RADAR2LIDAR__TRAINING__EPOCHS": "3", "RADAR2LIDAR__MODEL__BASE_CHANNELS": "8"}
    cfg = load_config("paper", f, ["training.epochs=4"], environ=env)
    assert cfg.training.epochs == 4
    assert cfg.training.margin == 0.5
    assert cfg.model.base_channels == 8


def test_yaml_roundtrip(tmp_path):
    cfg = load_config("cpu", overrides=["representation.rings=20"])
    cfg.save(tmp_path / "config.yaml")
    again = load_config("paper", tmp_path / "config.yaml", environ={})
    assert again == cfg


@pytest.mark.parametrize(
    "override", ["training.epochs=0", "training.nope=1", "bogus", "model.variant=huge"]
)
def test_bad_overrides_are_clear(override):
    with pytest.raises(ConfigError):
        load_config("paper", overrides=[override], environ={})


def test_unknown_preset():
    with pytest.raises(ConfigError, match="unknown preset"):
        load_config("gpu-cluster")


def test_bad_yaml_names_the_file(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match="bad.yaml"):
        load_config("paper", f)


def test_representation_digest_tracks_changes():
    a = Radar2LidarConfig().representation
    b = a.model_copy(update={"rings": 20})
    assert a.digest() != b.digest() and a.digest() == Radar2LidarConfig().representation.digest()
