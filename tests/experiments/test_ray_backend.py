"""`samarl sweep --backend ray`: the same runs as Ray tasks, the same results layout."""

import json
import sys

import pytest
from tiny_runs import run_files, tiny_grid

from samarl.env.config import ConfigError
from samarl.experiments.sweep import sweep


def test_without_ray_the_ray_backend_names_the_extra_before_writing_anything(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(ConfigError, match=r"pip install 'samarl\[ray\]'"):
        sweep(tiny_grid(), tmp_path / "sweep", backend="ray", progress=False, log=lambda line: None)
    assert not (tmp_path / "sweep").exists()


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray", reason="Ray is not installed (the optional extra: pip install 'samarl[ray]')")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_a_ray_sweep_writes_the_same_runs_as_the_local_backend(ray_instance, local_sweep, tmp_path):
    local, _, _ = local_sweep
    out = tmp_path / "ray"
    result = sweep(tiny_grid(), out, backend="ray", progress=False, log=lambda line: None)
    assert [(o.run, o.status) for o in result.outcomes] == [
        ("mappo/4v2-calm/seed0", "trained"),
        ("mappo/4v2-calm/seed1", "trained"),
    ]
    assert ray_instance.is_initialized()  # the sweep used the instance it found and left it running
    layout = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_dir() and p.name != "tb")
    assert layout == sorted(str(p.relative_to(local)) for p in local.rglob("*") if p.is_dir() and p.name != "tb")
    for leaf in ("mappo/4v2-calm/seed0", "mappo/4v2-calm/seed1"):
        assert run_files(out / leaf) == run_files(local / leaf)
        ray_eval = json.loads((out / leaf / "eval_final.json").read_text())
        local_eval = json.loads((local / leaf / "eval_final.json").read_text())
        assert ray_eval == local_eval
    assert json.loads((out / "sweep.json").read_text())["backend"] == "ray"
