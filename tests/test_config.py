"""The typed config loader: strict keys, types, base files, overrides."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from hpd_rearrange.config import ConfigError, load_config, to_dict
from hpd_rearrange.train.config import TrainConfig


@dataclass
class Inner:
    lr: float = 1e-3
    name: str = "a"
    tasks: dict[str, int] = field(default_factory=lambda: {"main": 2, "pick": 1})
    layers: list[int] = field(default_factory=lambda: [8, 8])
    maybe: int | None = None


@dataclass
class Outer:
    inner: Inner = field(default_factory=Inner)
    steps: int = 10
    flag: bool = False


def test_yaml_and_overrides_build_typed_values(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("steps: 1e3\ninner:\n  lr: 1e-4\n  tasks: {main: 4}\n")
    cfg = load_config(Outer, f, ["inner.layers=[4, 2]", "flag=true", "inner.maybe=3", "inner.tasks.open=1"])
    assert cfg.steps == 1000 and isinstance(cfg.steps, int)
    assert cfg.inner.lr == pytest.approx(1e-4) and isinstance(cfg.inner.lr, float)
    # A dict in a file replaces the default dict; a dotted override edits one entry.
    assert cfg.inner.tasks == {"main": 4, "open": 1}
    assert cfg.inner.layers == [4, 2] and cfg.flag is True and cfg.inner.maybe == 3
    assert to_dict(cfg)["inner"]["tasks"] == {"main": 4, "open": 1}


def test_unknown_keys_name_the_file_and_key(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("inner:\n  lrr: 0.1\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: inner\.lrr: unknown key"):
        load_config(Outer, f)
    with pytest.raises(ConfigError, match=r"command line: 'inner\.nope=1': unknown key inner\.nope"):
        load_config(Outer, None, ["inner.nope=1"])


def test_wrong_types_name_key_and_value(tmp_path):
    with pytest.raises(ConfigError, match=r"inner\.lr: expected float, got 'fast'"):
        load_config(Outer, None, ["inner.lr=fast"])
    with pytest.raises(ConfigError, match=r"flag: expected true/false, got 3"):
        load_config(Outer, None, ["flag=3"])
    with pytest.raises(ConfigError, match=r"steps: expected int, got 2.5"):
        load_config(Outer, None, ["steps=2.5"])
    with pytest.raises(ConfigError, match="not of the form"):
        load_config(Outer, None, ["steps"])


def test_base_files_merge_and_cycles_are_errors(tmp_path):
    (tmp_path / "a.yaml").write_text("steps: 5\ninner:\n  name: base\n  lr: 0.5\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\ninner:\n  lr: 0.25\n")
    cfg = load_config(Outer, tmp_path / "b.yaml")
    assert (cfg.steps, cfg.inner.name, cfg.inner.lr) == (5, "base", 0.25)
    (tmp_path / "c.yaml").write_text("base: d.yaml\n")
    (tmp_path / "d.yaml").write_text("base: c.yaml\n")
    with pytest.raises(ConfigError, match="cycle"):
        load_config(Outer, tmp_path / "c.yaml")


def test_train_config_validates_its_sections():
    cfg = load_config(TrainConfig, None, ["ppo.lr=1e-4", "env.workers=2", "ssd.subskills=[pick, place]"])
    assert cfg.ppo.lr == pytest.approx(1e-4) and cfg.env.workers == 2 and cfg.ssd.subskills == ["pick", "place"]
    with pytest.raises(ConfigError, match="ssd.subskills"):
        load_config(TrainConfig, None, ["ssd.subskills=[juggle]"])
    with pytest.raises(ConfigError, match="finetune.prior"):
        load_config(TrainConfig, None, ["finetune.method=spd"])
    with pytest.raises(ConfigError, match="env.obs_modes"):
        load_config(TrainConfig, None, ["env.obs_modes=depth"])
