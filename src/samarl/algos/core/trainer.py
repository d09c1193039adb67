"""The training loop: any `Algorithm` on any `BatchedMultiAgentEnv`, driven by a `TrainerConfig`.

One iteration (B = num_envs environments stepped together):

    actions = uniform(-1, 1)                     while env_steps < warmup_steps
            = algo.act(obs, state, deterministic=False)   afterwards
    after = env.step(actions)                    # ended episodes reset automatically
    algo.record(before, actions, after)
    env_steps += B
    if env_steps >= warmup_steps and algo.ready():
        credit += updates_per_step; run int(credit) calls of algo.update()
    evaluate every eval_interval env steps; checkpoint every checkpoint_interval env steps

`updates_per_step` counts updates per *batched* step, so the update-to-data ratio (updates per
transition) is updates_per_step / num_envs. On-policy algorithms are `ready()` once per rollout
and run one `update()` (all their epochs) per rollout with updates_per_step = 1.

An algorithm that is `SelfCollecting` (MA-A3C: worker processes with environments of their own)
replaces the first part of the iteration: `collected = algo.collect(env, steps to the next
evaluation, checkpoint or end)`, and `env_steps += collected.env_steps`; its episodes and metrics
are logged the same way. Warm-up and `updates_per_step` do not apply to it.

**Episode return** (the number on every convergence curve): the sum over the episode's steps of
the reward averaged over agents, R = sum_t (1/N) sum_i r_{t,i}. The same aggregation is logged for
every reward extra (`reward_scene` as `return_scene`, `reward_general` as `return_general`) and
every entry of `StepResult.info["reward_components"]` (a dict of [B, N] tensors, when the
environment provides it).

Run directory: `run.json` (configuration and metadata), `episodes.jsonl` (one line per finished
training episode), `eval.jsonl` (one line per evaluation), `tb/` (TensorBoard), `checkpoint.pt`
(written atomically: a temporary file, then `os.replace`). `Trainer.resume(run_dir, algo, env)`
restores models, optimisers, normalisers, replay buffer, counters, every random generator, the
environment (when it has `state_dict`, which makes the continuation exact) and the episodes in
progress, truncates the logs to the checkpoint, and carries on.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import torch
from pydantic import Field
from tqdm import tqdm

from samarl import checkpoint
from samarl.algos.core.algorithm import Algorithm, Scheduled, SelfCollecting
from samarl.algos.core.seeding import derive_seed, global_rng_state, make_generator, set_global_rng_state
from samarl.configbase import StrictModel
from samarl.extras import available
from samarl.env.spec import BatchedMultiAgentEnv, StepResult, reward_extras

CHECKPOINT_FORMAT = 2


class _NoCurves:
    """Stands in for TensorBoard's SummaryWriter when tensorboard is not installed."""

    def add_scalar(self, *args: Any, **kwargs: Any) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


PROGRESS_EVERY_S = 10.0
"""Seconds between rewrites of run_dir/progress.json (and at every evaluation and at the end)."""

Evaluate = Callable[[Algorithm, int], Mapping[str, float]]
"""evaluate(algo, episodes) -> scalar metrics, with the deterministic policy."""


class TrainerConfig(StrictModel):
    total_env_steps: int = Field(100_000, ge=1, description="transitions to collect, summed over environments")
    num_envs: int = Field(8, ge=1, description="environments stepped together (must match the env)")
    warmup_steps: int = Field(10_000, ge=0, description="env steps with uniform random actions and no updates")
    updates_per_step: float = Field(1.0, gt=0.0, description="algo.update() calls per batched env step")
    eval_interval: int = Field(10_000, ge=0, description="env steps between evaluations; 0: only at the end")
    eval_episodes: int = Field(20, ge=1)
    checkpoint_interval: int = Field(50_000, ge=0, description="env steps between checkpoints; 0: only at the end")
    log_interval: int = Field(1_000, ge=1, description="env steps between logs of averaged update metrics")
    seed: int = 0
    run_dir: str = "runs/default"
    progress: bool = True
    torch_threads: int = Field(1, ge=1, description="intra-op CPU threads; small networks run fastest on one")
    init_from: str | None = Field(
        None,
        description="run directory whose trained policy starts this run (on-policy algorithms; "
        "samarl.experiments.train loads it, the trainer records it)",
    )


# -------------------------------------------------------------------------------- episodes


class EpisodeTracker:
    """Sums rewards of the B episodes in progress; `step` returns the records of those that ended."""

    def __init__(self, num_envs: int, n_agents: int, device: torch.device) -> None:
        self.sums: dict[str, torch.Tensor] = {}  # name -> [B, N] running sum over steps
        self.length = torch.zeros(num_envs, dtype=torch.long, device=device)  # [B]
        self.shape, self.device = (num_envs, n_agents), device

    def _add(self, name: str, value: torch.Tensor) -> None:
        if name not in self.sums:
            self.sums[name] = torch.zeros(self.shape, dtype=torch.float64, device=self.device)
        self.sums[name] += value.to(self.device, torch.float64)

    def step(self, after: StepResult) -> list[dict[str, float]]:
        self._add("return", after.reward)
        for name in reward_extras(list(after.extras)):  # reward_scene -> return_scene
            self._add(f"return_{name.removeprefix('reward_')}", after.extras[name])
        for name, value in after.info.get("reward_components", {}).items():
            self._add(f"return_{name}", value)
        self.length += 1
        done = after.done.to(self.device)
        records = []
        if bool(done.any()):
            means = {name: s.mean(dim=1) for name, s in self.sums.items()}  # sum over steps, mean over agents
            for k in torch.nonzero(done).flatten().tolist():
                rec = {name: float(m[k]) for name, m in means.items()}
                rec["length"] = int(self.length[k])
                rec["terminated"] = bool(after.terminated[k])
                records.append(rec)
            for s in self.sums.values():
                s[done] = 0.0
            self.length[done] = 0
        return records

    def state_dict(self) -> dict[str, Any]:
        return {"sums": {k: v.cpu() for k, v in self.sums.items()}, "length": self.length.cpu()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.sums = {k: v.to(self.device) for k, v in state["sums"].items()}
        self.length = state["length"].to(self.device)


@torch.no_grad()
def evaluate_returns(
    env: BatchedMultiAgentEnv, algo: Algorithm, episodes: int, seed: int, *, deterministic: bool = True
) -> dict[str, float]:
    """Run the policy for `episodes` episodes on `env` reset with `seed` (the same episodes at
    every evaluation, disjoint from training when the seed is); mean and std of the episode return
    and of its parts. `deterministic=False`: the stochastic actions the policy collects with (drawn
    from the algorithm's own generator)."""
    result = env.reset(seed=seed)
    tracker = EpisodeTracker(env.num_envs, env.spec.n_agents, torch.device("cpu"))
    records: list[dict[str, float]] = []
    while len(records) < episodes:
        actions = algo.act(result.obs, result.state, deterministic=deterministic)
        result = env.step(actions.to(env.device))
        records.extend(tracker.step(result))
    records = records[:episodes]
    out: dict[str, float] = {"episodes": float(episodes)}
    for key in records[0]:
        values = np.array([r[key] for r in records], dtype=np.float64)
        out[f"{key}_mean"] = float(values.mean())
        if key.startswith("return"):
            out[f"{key}_std"] = float(values.std())
    return out


def return_evaluator(env: BatchedMultiAgentEnv, seed: int) -> Evaluate:
    """An `evaluate(algo, episodes)` callback that reports episode returns on `env`."""
    return lambda algo, episodes: evaluate_returns(env, algo, episodes, seed)


# -------------------------------------------------------------------------------- trainer


class Trainer:
    def __init__(
        self,
        config: TrainerConfig,
        algo: Algorithm,
        env: BatchedMultiAgentEnv,
        evaluate: Evaluate | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        if env.num_envs != config.num_envs:
            raise ValueError(f"config.num_envs={config.num_envs} but the environment has {env.num_envs}")
        if env.spec != algo.spec:
            raise ValueError(f"algorithm built for {algo.spec}, environment is {env.spec}")
        self.config, self.algo, self.env, self.evaluate = config, algo, env, evaluate
        self.run_dir = Path(config.run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.checkpoint_path = self.run_dir / "checkpoint.pt"
        # With a few thousand rows per matmul, more threads only add synchronisation; on a shared
        # two-core machine a second thread made each small kernel ~100x slower (measured).
        torch.set_num_threads(config.torch_threads)
        self.generator = make_generator(derive_seed(config.seed, 2))  # warm-up actions
        random.seed(config.seed)
        np.random.seed(config.seed % 2**32)
        torch.manual_seed(config.seed)
        self.env_steps = self.updates = self.episodes = 0
        self.wall_s = 0.0  # seconds of train() before this call's start, over every sitting of the run
        self._wall_start: float | None = None
        self._sitting_steps = 0  # env steps at the start of this sitting
        self._progress_written = -math.inf
        self.update_credit = 0.0
        self.next_eval = config.eval_interval or math.inf
        self.next_checkpoint = config.checkpoint_interval or math.inf
        self.next_log = config.log_interval
        self.tracker = EpisodeTracker(env.num_envs, env.spec.n_agents, torch.device("cpu"))
        self.current: StepResult | None = None
        self.last_eval: dict[str, float] = {}
        self._update_sums: dict[str, float] = {}
        self._update_count = 0
        self._writer: Any = None  # a TensorBoard SummaryWriter, or _NoCurves without the [train] extra
        meta = {
            "trainer": config.model_dump(mode="json"),
            "algorithm": algo.name,
            "algorithm_config": algo.config.model_dump(mode="json") if hasattr(algo, "config") else None,
            "env_spec": dataclasses.asdict(env.spec),
            **(metadata or {}),
        }
        (self.run_dir / "run.json").write_text(json.dumps(meta, indent=2))

    # ---------------------------------------------------------------- logging

    @property
    def writer(self) -> Any:
        if self._writer is None:
            if available("tensorboard"):
                from torch.utils.tensorboard import SummaryWriter

                self._writer = SummaryWriter(
                    str(self.run_dir / "tb"), purge_step=self.env_steps + 1 if self.env_steps else None
                )
            else:
                print(
                    f"{self.run_dir}: no TensorBoard curves (tensorboard is not installed: pip install "
                    "'samarl[train]'); episodes.jsonl and eval.jsonl hold them",
                    file=sys.stderr,
                )
                self._writer = _NoCurves()
        return self._writer

    def _append_jsonl(self, name: str, records: list[Mapping[str, Any]]) -> None:
        with open(self.run_dir / name, "a") as fh:
            fh.write("".join(json.dumps(record) + "\n" for record in records))

    def _log_episodes(self, records: list[dict[str, float]]) -> None:
        """One line per episode in episodes.jsonl; their means in TensorBoard (with thousands of worlds,
        episodes end by the thousand in one step)."""
        if not records:
            return
        first = self.episodes + 1
        self.episodes += len(records)
        self._append_jsonl(
            "episodes.jsonl",
            [{"env_step": self.env_steps, "episode": first + k, **record} for k, record in enumerate(records)],
        )
        for key in records[0]:
            if key.startswith("return") or key == "length":
                self.writer.add_scalar(
                    f"train/episode_{key}", float(np.mean([r[key] for r in records])), self.env_steps
                )

    def _log_updates(self) -> None:
        if self._update_count:
            for key, total in self._update_sums.items():
                self.writer.add_scalar(f"update/{key}", total / self._update_count, self.env_steps)
        self.writer.add_scalar("update/count", self.updates, self.env_steps)
        self._update_sums, self._update_count = {}, 0

    def _run_evaluation(self) -> None:
        if self.evaluate is None:
            return
        metrics = dict(self.evaluate(self.algo, self.config.eval_episodes))
        self.last_eval = {"env_step": self.env_steps, "wall_s": round(self.wall_seconds(), 2), **metrics}
        self._append_jsonl("eval.jsonl", [self.last_eval])
        for key, value in metrics.items():
            self.writer.add_scalar(f"eval/{key}", value, self.env_steps)

    def wall_seconds(self) -> float:
        """Wall-clock seconds the run has trained, evaluations included, summed over resumed sittings."""
        return self.wall_s + (time.perf_counter() - self._wall_start if self._wall_start is not None else 0.0)

    # ---------------------------------------------------------------- the loop

    def _iteration(self) -> None:
        if isinstance(self.algo, SelfCollecting):
            self._self_collected_steps()
        else:
            self._trainer_collected_steps()
        self._periodic()

    def _self_collected_steps(self) -> None:
        """An algorithm with its own environments (MA-A3C) runs until the next evaluation,
        checkpoint or the end of the budget; its environment steps count toward the budget."""
        horizon = min(self.config.total_env_steps, self.next_eval, self.next_checkpoint)
        collected = self.algo.collect(self.env, max(1, int(horizon - self.env_steps)))
        self.env_steps += collected.env_steps
        self._log_episodes(collected.episodes)
        for key, value in collected.metrics.items():
            self._update_sums[key] = self._update_sums.get(key, 0.0) + float(value)
        self._update_count += 1
        self.updates += collected.updates

    def _trainer_collected_steps(self) -> None:
        cfg, algo, env = self.config, self.algo, self.env
        before = self.current
        if self.env_steps < cfg.warmup_steps:
            shape = (env.num_envs, env.spec.n_agents, env.spec.act_dim)
            # Drawn on the CPU from the trainer's generator, the same stream on any device, then moved.
            actions = torch.rand(shape, generator=self.generator, device="cpu") * 2.0 - 1.0
        else:
            actions = algo.act(before.obs, before.state, deterministic=False)
        after = env.step(actions.to(env.device))
        algo.record(before, actions, after)
        self.current = after
        self.env_steps += env.num_envs
        self._log_episodes(self.tracker.step(after))
        if self.env_steps >= cfg.warmup_steps and algo.ready():
            if isinstance(algo, Scheduled):
                algo.set_progress(self.env_steps / cfg.total_env_steps)
            self.update_credit += cfg.updates_per_step
            while self.update_credit >= 1.0:
                self.update_credit -= 1.0
                for key, value in algo.update().items():
                    self._update_sums[key] = self._update_sums.get(key, 0.0) + float(value)
                self._update_count += 1
                self.updates += 1

    def _write_progress(self) -> None:
        """run_dir/progress.json, for whoever watches the run (the sweep's progress lines): steps done
        and planned, wall time, the rate of this sitting, the latest evaluation. Written atomically."""
        now = time.perf_counter()
        self._progress_written = now
        sitting_s = now - self._wall_start if self._wall_start is not None else 0.0
        rate = (self.env_steps - self._sitting_steps) / sitting_s if sitting_s > 0 else None
        latest = {
            k: self.last_eval[k] for k in ("env_step", "wall_s", "accuracy_mean", "return_mean") if k in self.last_eval
        }
        payload = {
            "env_steps": self.env_steps,
            "total_env_steps": self.config.total_env_steps,
            "wall_s": round(self.wall_seconds(), 2),
            "env_steps_per_s": rate,
            "last_eval": latest,
        }
        tmp = self.run_dir / "progress.json.tmp"
        tmp.write_text(json.dumps(payload))
        os.replace(tmp, self.run_dir / "progress.json")

    def _periodic(self) -> None:
        cfg = self.config
        if time.perf_counter() - self._progress_written >= PROGRESS_EVERY_S:
            self._write_progress()
        if self.env_steps >= self.next_log:
            self._log_updates()
            self.next_log += cfg.log_interval
        if self.env_steps >= self.next_eval:
            self._run_evaluation()
            self.next_eval += cfg.eval_interval
            self._write_progress()
        if self.env_steps >= self.next_checkpoint:
            self.save_checkpoint()
            self.next_checkpoint += cfg.checkpoint_interval

    def train(self) -> dict[str, Any]:
        """Run until `total_env_steps`; evaluate and checkpoint at the end. Returns a summary."""
        cfg = self.config
        if self.current is None:
            self.current = self.env.reset(seed=derive_seed(cfg.seed, 3))
            self.algo.restart_episodes()
        bar = tqdm(
            total=cfg.total_env_steps, initial=self.env_steps, unit="step", disable=not cfg.progress, dynamic_ncols=True
        )
        start_steps, start_time = self.env_steps, time.perf_counter()
        self._wall_start, self._sitting_steps = start_time, self.env_steps
        iteration = 0
        while self.env_steps < cfg.total_env_steps:
            done_before = self.env_steps
            self._iteration()
            bar.update(self.env_steps - done_before)
            iteration += 1
            if iteration % 100 == 0:
                bar.set_postfix(episodes=self.episodes, updates=self.updates, refresh=False)
        bar.close()
        elapsed = time.perf_counter() - start_time
        if self.last_eval.get("env_step") != self.env_steps:
            self._run_evaluation()
        self.save_checkpoint()
        self._write_progress()
        self.wall_s, self._wall_start = self.wall_seconds(), None
        self.writer.add_scalar(
            "time/env_steps_per_s", (self.env_steps - start_steps) / max(elapsed, 1e-9), self.env_steps
        )
        self.writer.flush()
        return {
            "env_steps": self.env_steps,
            "updates": self.updates,
            "episodes": self.episodes,
            "seconds": elapsed,
            "last_eval": self.last_eval,
        }

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    # ---------------------------------------------------------------- checkpoints

    def save_checkpoint(self) -> Path:
        """Everything needed to continue exactly, written atomically to run_dir/checkpoint.pt."""
        payload = {
            "format": CHECKPOINT_FORMAT,
            "trainer_config": self.config.model_dump(mode="json"),
            "counters": {
                "env_steps": self.env_steps,
                "updates": self.updates,
                "episodes": self.episodes,
                "update_credit": self.update_credit,
                "next_eval": self.next_eval,
                "next_checkpoint": self.next_checkpoint,
                "next_log": self.next_log,
                "wall_s": self.wall_seconds(),
            },
            "update_sums": (self._update_sums, self._update_count),
            "last_eval": self.last_eval,
            "algo": self.algo.state_dict(),
            "env": self.env.state_dict() if hasattr(self.env, "state_dict") else None,
            "current": None
            if self.current is None
            else {f.name: getattr(self.current, f.name) for f in dataclasses.fields(self.current)},
            "tracker": self.tracker.state_dict(),
            "rng": {"trainer": self.generator.get_state(), "global": global_rng_state()},
        }
        if self._writer is not None:
            self._writer.flush()
        return checkpoint.save(payload, self.checkpoint_path)

    @classmethod
    def resume(
        cls,
        run_dir: str | os.PathLike,
        algo: Algorithm,
        env: BatchedMultiAgentEnv,
        evaluate: Evaluate | None = None,
        total_env_steps: int | None = None,
    ) -> "Trainer":
        """Continue the run in `run_dir` from its checkpoint, with a freshly built `algo` and `env`
        of the same kind (see run.json); `total_env_steps` may extend the run."""
        run_dir = Path(run_dir)
        path = run_dir / "checkpoint.pt"
        payload = checkpoint.load(path)  # data only: a checkpoint cannot run code (samarl.checkpoint)
        if payload.get("format") != CHECKPOINT_FORMAT:
            raise checkpoint.CheckpointError(
                f"{path} has checkpoint format {payload.get('format')!r}, this version reads {CHECKPOINT_FORMAT!r}: "
                "train the run again with this version"
            )
        cfg_data = dict(payload["trainer_config"], run_dir=str(run_dir))
        if total_env_steps is not None:
            cfg_data["total_env_steps"] = total_env_steps
        config = TrainerConfig.model_validate(cfg_data)
        metadata = {
            k: v
            for k, v in json.loads((run_dir / "run.json").read_text()).items()
            if k not in ("trainer", "algorithm", "algorithm_config", "env_spec")
        }
        trainer = cls(config, algo, env, evaluate, metadata)
        counters = payload["counters"]
        trainer.env_steps, trainer.updates, trainer.episodes = (
            counters["env_steps"],
            counters["updates"],
            counters["episodes"],
        )
        trainer.update_credit = counters["update_credit"]
        trainer.wall_s = counters.get("wall_s", 0.0)  # absent from checkpoints written before it was kept
        trainer.next_eval, trainer.next_checkpoint, trainer.next_log = (
            counters["next_eval"],
            counters["next_checkpoint"],
            counters["next_log"],
        )
        trainer._update_sums, trainer._update_count = payload["update_sums"]
        trainer.last_eval = payload["last_eval"]
        algo.load_state_dict(payload["algo"])
        trainer.tracker.load_state_dict(payload["tracker"])
        trainer.generator.set_state(payload["rng"]["trainer"])
        if payload["env"] is not None and hasattr(env, "load_state_dict"):
            env.load_state_dict(payload["env"])
            current = payload["current"]
            trainer.current = StepResult.from_fields(
                {k: (v.to(env.device) if isinstance(v, torch.Tensor) else v) for k, v in current.items()}
            )
            trainer.current.extras = {k: v.to(env.device) for k, v in trainer.current.extras.items()}
        else:
            # No environment state: start fresh episodes (the continuation is then not exact).
            trainer.current = env.reset(seed=derive_seed(config.seed, 4, trainer.env_steps))
            algo.restart_episodes()
            trainer.tracker = EpisodeTracker(env.num_envs, env.spec.n_agents, torch.device("cpu"))
        set_global_rng_state(payload["rng"]["global"])
        for name in ("episodes.jsonl", "eval.jsonl"):
            _truncate_jsonl(run_dir / name, trainer.env_steps)
        return trainer


def _truncate_jsonl(path: Path, env_steps: int) -> None:
    """Keep the lines logged up to the checkpoint (a killed run may have written more, or half a line)."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if record.get("env_step", 0) <= env_steps:
            kept.append(line)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(k + "\n" for k in kept))
    os.replace(tmp, path)
