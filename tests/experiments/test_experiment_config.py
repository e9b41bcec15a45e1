"""The one experiment configuration type and the table of experiments (robocal.experiments.base)."""

from __future__ import annotations

import inspect
import json
from dataclasses import dataclass

import pytest

from robocal.errors import DataError, ParameterError, UnknownNameError
from robocal.experiments.base import EXPERIMENTS, ExperimentConfig, NullReporter, as_reporter, get_experiment
from robocal.validation import Interval


@dataclass(frozen=True)
class _Cfg(ExperimentConfig):
    n: int = 10
    rate: float = 0.5
    sizes: tuple[int, ...] = (1, 2)
    mode: str = "a"
    cap: int | None = None
    flag: bool = False

    _param_constraints = {"n": [Interval(int, 1, None)], "rate": [Interval(float, 0, 1)]}

    def check(self) -> None:
        if self.cap is not None and self.cap < self.n:
            self._fail(f"cap must be >= n; got cap={self.cap}, n={self.n}.")

    @classmethod
    def quick(cls, seed: int = 0):
        return cls(seed=seed, n=2)


@pytest.mark.parametrize("kw, words", [
    ({"n": 0}, "n must be"), ({"n": 2.5}, "n must be"), ({"rate": 1.5}, "rate must be"),
    ({"rate": float("nan")}, "rate must be"), ({"sizes": [1, 2]}, "sizes must be"), ({"mode": 3}, "mode must be"),
    ({"flag": 1}, "flag must be"), ({"seed": -1}, "seed must be"), ({"cap": 3, "n": 5}, "cap must be >= n"),
])
def test_bad_fields_are_named(kw, words):
    with pytest.raises(ParameterError, match=words) as ei:
        _Cfg(**kw)
    assert "_Cfg" in str(ei.value)


def test_round_trip_through_dict_json_and_yaml(tmp_path):
    c = _Cfg(seed=3, n=4, sizes=(5, 6, 7), cap=9, flag=True)
    d = c.to_dict()
    assert d["sizes"] == [5, 6, 7] and json.loads(json.dumps(d)) == d
    assert _Cfg.from_dict(d) == c
    (tmp_path / "c.json").write_text(json.dumps(d))
    assert _Cfg.from_file(tmp_path / "c.json") == c
    (tmp_path / "c.yaml").write_text("n: 4\nsizes: [5, 6, 7]\ncap: 9\nflag: true\nseed: 3\n")
    assert _Cfg.from_file(tmp_path / "c.yaml") == c
    # a results.json is accepted: its "config" entry is read
    (tmp_path / "results.json").write_text(json.dumps({"experiment": "x", "seed": 3, "config": d, "summary": {}}))
    assert _Cfg.from_file(tmp_path / "results.json") == c
    # partial files fill from base
    (tmp_path / "p.json").write_text('{"n": 7}')
    assert _Cfg.from_file(tmp_path / "p.json", base=_Cfg.quick(5)) == _Cfg(seed=5, n=7)


def test_unknown_fields_and_bad_files(tmp_path):
    with pytest.raises(UnknownNameError, match="valid ones are"):
        _Cfg().replace(epochs=3)
    with pytest.raises(UnknownNameError, match="epochs"):
        _Cfg.from_dict({"epochs": 3})
    (tmp_path / "bad.json").write_text("{n: 3")
    with pytest.raises(DataError, match="not valid JSON"):
        _Cfg.from_file(tmp_path / "bad.json")
    with pytest.raises(DataError, match="cannot read"):
        _Cfg.from_file(tmp_path / "missing.json")
    with pytest.raises(DataError, match="mapping"):
        _Cfg.from_dict([1, 2])


def test_reporters():
    seen = []
    r = as_reporter(seen.append)
    r.log("a")
    r.start(3, "x")
    r.advance()
    r.stop()
    assert seen == ["a"]
    assert isinstance(as_reporter(None), NullReporter)
    with pytest.raises(ParameterError, match="reporter"):
        as_reporter(42)


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_every_experiment_has_one_config_type_and_one_run_signature(name):
    exp = get_experiment(name)
    cls = exp.config_class
    assert issubclass(cls, ExperimentConfig)
    full, quick = cls(), cls.quick(1)
    assert quick.seed == 1 and quick != full
    assert cls.from_dict(full.to_dict()) == full and cls.from_dict(quick.to_dict()) == quick
    params = list(inspect.signature(exp._module().run).parameters.values())
    assert [p.name for p in params] == ["config", "out_dir", "reporter"]
    assert params[0].default is None and params[2].kind is inspect.Parameter.KEYWORD_ONLY


def test_unknown_experiment():
    with pytest.raises(UnknownNameError, match="irb120-geometric"):
        get_experiment("irb")


def test_resolve_takes_none_or_the_config_and_names_the_old_call_order(tmp_path):
    assert _Cfg.resolve(None) == _Cfg()
    c = _Cfg.quick(2)
    assert _Cfg.resolve(c) is c
    with pytest.raises(ParameterError, match="output folder is the second argument"):
        _Cfg.resolve(tmp_path)
    with pytest.raises(ParameterError, match="must be a _Cfg"):
        _Cfg.resolve({"n": 3})


@pytest.mark.parametrize("name", ["delta", "twin", "irb120-geometric"])
def test_every_run_refuses_the_old_call_order(name, tmp_path):
    with pytest.raises(ParameterError, match="second argument"):
        get_experiment(name)._module().run(tmp_path)
