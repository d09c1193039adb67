"""The training loop: episode bookkeeping, update schedule, checkpoints and exact resumption."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.core.trainer import Trainer, TrainerConfig, return_evaluator
from samarl.algos.registry import make_algorithm
from samarl.env.spec import EXTRAS, EnvSpec

SPEC = EnvSpec(n_agents=3, obs_dim=5, state_dim=7, act_dim=2, n_scenes=4, episode_limit=6, extras=tuple(EXTRAS))
ALGO = {"batch_size": 16, "buffer_size": 400, "hidden": [16, 16]}


def make_env(kind, seed):
    if kind == "mpe":
        from samarl.env.mpe import make_mpe_env

        return make_mpe_env(num_envs=2, seed=seed)
    return SyntheticEnv(SPEC, num_envs=2, seed=seed, terminate_prob=0.1)


def build_parts(kind="synthetic", algo_name="matd3"):
    env, eval_env = make_env(kind, 0), make_env(kind, 1000)
    algo = make_algorithm(algo_name, env.spec, ALGO, seed=0)
    return algo, env, return_evaluator(eval_env, seed=77)


def build_run(run_dir, total, kind="synthetic", checkpoint_interval=40):
    algo, env, evaluate = build_parts(kind)
    cfg = TrainerConfig(
        total_env_steps=total,
        num_envs=2,
        warmup_steps=20,
        updates_per_step=1.0,
        eval_interval=40,
        eval_episodes=2,
        checkpoint_interval=checkpoint_interval,
        log_interval=20,
        seed=5,
        run_dir=str(run_dir),
        progress=False,
    )
    return Trainer(cfg, algo, env, evaluate, metadata={"env": kind})


def read_jsonl(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def same_parameters(a, b):
    return all(torch.equal(p, q) for p, q in zip(a.actor.parameters(), b.actor.parameters())) and all(
        torch.equal(p, q) for p, q in zip(a.critic.parameters(), b.critic.parameters())
    )


class Recorder:
    """Passes an environment through, keeping every StepResult."""

    def __init__(self, env):
        self.env, self.results = env, []
        self.spec, self.num_envs, self.device = env.spec, env.num_envs, env.device

    def reset(self, seed=None):
        return self.env.reset(seed)

    def step(self, actions):
        self.results.append(self.env.step(actions))
        return self.results[-1]


def test_episode_return_is_the_sum_over_steps_of_the_mean_over_agents(tmp_path):
    algo, env, _ = build_parts()
    rec = Recorder(env)
    cfg = TrainerConfig(
        total_env_steps=60,
        num_envs=2,
        warmup_steps=60,
        eval_interval=0,
        checkpoint_interval=0,
        run_dir=str(tmp_path),
        progress=False,
    )
    Trainer(cfg, algo, rec).train()
    expected, running = [], torch.zeros(2, dtype=torch.float64)
    scene = torch.zeros(2, dtype=torch.float64)
    for r in rec.results:
        running += r.reward.double().mean(1)
        scene += r.extras["reward_scene"].double().mean(1)
        for k in torch.nonzero(r.done).flatten().tolist():
            expected.append((running[k].item(), scene[k].item()))
            running[k] = scene[k] = 0.0
    logged = read_jsonl(tmp_path / "episodes.jsonl")
    assert len(logged) == len(expected) > 0
    for rec_, (ret, ret_scene) in zip(logged, expected):
        assert rec_["return"] == pytest.approx(ret) and rec_["return_scene"] == pytest.approx(ret_scene)


def test_warmup_acts_at_random_and_updates_follow_the_update_to_data_ratio(tmp_path):
    algo, env, _ = build_parts()
    calls = []
    original_act = algo.act
    algo.act = lambda *a, **k: calls.append(1) or original_act(*a, **k)
    cfg = TrainerConfig(
        total_env_steps=100,
        num_envs=2,
        warmup_steps=40,
        updates_per_step=0.5,
        eval_interval=0,
        checkpoint_interval=0,
        run_dir=str(tmp_path),
        progress=False,
    )
    trainer = Trainer(cfg, algo, env)
    out = trainer.train()
    assert len(calls) == 30  # steps 40..98 act through the policy, steps 0..38 are uniform
    assert out["updates"] == 15  # 30 batched steps after warm-up at 0.5 updates each
    assert algo.updates == 15


def test_checkpoint_is_written_atomically_and_holds_the_whole_run(tmp_path):
    trainer = build_run(tmp_path, total=40)
    trainer.train()
    assert (tmp_path / "checkpoint.pt").exists() and not list(tmp_path.glob("*.tmp"))
    payload = torch.load(tmp_path / "checkpoint.pt", weights_only=True)  # data only: it cannot run code
    assert {"algo", "env", "current", "tracker", "rng", "counters"} <= set(payload)
    assert payload["algo"]["replay"]["size"] == 40
    assert {"python", "numpy", "torch"} <= set(payload["rng"]["global"])
    assert payload["counters"]["env_steps"] == 40
    assert json.loads((tmp_path / "run.json").read_text())["algorithm"] == "matd3"


@pytest.mark.parametrize("kind", ["synthetic", "mpe"])
def test_resume_continues_exactly_as_an_uninterrupted_run(tmp_path, kind):
    full = build_run(tmp_path / "full", total=120, kind=kind)
    full.train()
    first = build_run(tmp_path / "split", total=60, kind=kind)
    first.train()
    algo, env, evaluate = build_parts(kind)
    resumed = Trainer.resume(tmp_path / "split", algo, env, evaluate, total_env_steps=120)
    resumed.train()
    assert same_parameters(full.algo, resumed.algo)
    assert read_jsonl(tmp_path / "full" / "episodes.jsonl") == read_jsonl(tmp_path / "split" / "episodes.jsonl")
    # The split run also evaluated where its first part ended (step 60); otherwise the same.
    # Wall times differ between runs; they grow along each run, over the resumed sitting too.
    split = read_jsonl(tmp_path / "split" / "eval.jsonl")
    assert all(a["wall_s"] <= b["wall_s"] for a, b in zip(split, split[1:]))
    split_evals = [{k: v for k, v in e.items() if k != "wall_s"} for e in split if e["env_step"] != 60]
    assert [
        {k: v for k, v in e.items() if k != "wall_s"} for e in read_jsonl(tmp_path / "full" / "eval.jsonl")
    ] == split_evals
    obs = full.current.obs
    assert torch.equal(full.algo.act(obs, None, deterministic=False), resumed.algo.act(obs, None, deterministic=False))
    assert torch.equal(full.generator.get_state(), resumed.generator.get_state())
    assert full.updates == resumed.updates and full.episodes == resumed.episodes


KILLED_RUN = """
import sys, torch
torch.set_num_threads(1)
sys.path.insert(0, {tests!r})
from test_core_trainer import build_run
build_run({run_dir!r}, total=10**7, checkpoint_interval=40).train()
"""


def test_a_killed_run_resumes_from_its_last_checkpoint(tmp_path):
    torch.set_num_threads(1)
    run_dir = tmp_path / "killed"
    script = KILLED_RUN.format(tests=str(Path(__file__).parent), run_dir=str(run_dir))
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        # A bound on waiting, not a speed check: on a loaded machine (a low-priority test run beside
        # training) the child's start-up alone, Python and torch, can take a minute.
        deadline = time.time() + 300
        while not (run_dir / "checkpoint.pt").exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.time() < deadline, "no checkpoint within 300 s"
            time.sleep(0.05)
        time.sleep(0.3)  # let it run on past the checkpoint, so the logs hold lines to discard
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    saved = torch.load(run_dir / "checkpoint.pt", weights_only=True)["counters"]["env_steps"]
    total = saved + 60
    algo, env, evaluate = build_parts()
    resumed = Trainer.resume(run_dir, algo, env, evaluate, total_env_steps=total)
    resumed.train()
    reference = build_run(tmp_path / "reference", total=total)
    reference.train()
    assert same_parameters(reference.algo, resumed.algo)
    assert read_jsonl(tmp_path / "reference" / "episodes.jsonl") == read_jsonl(run_dir / "episodes.jsonl")


def test_mismatched_environment_is_rejected(tmp_path):
    algo, _, _ = build_parts()
    cfg = TrainerConfig(num_envs=3, run_dir=str(tmp_path), progress=False)
    with pytest.raises(ValueError, match="num_envs"):
        Trainer(cfg, algo, SyntheticEnv(SPEC, num_envs=2))
