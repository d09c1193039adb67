"""Robustness of trained policies under faults and interference: `samarl robustness`.

Every policy (a trained run's, or the scripted controller's) is evaluated on the worlds of its
final evaluation (seed 2,000,000 + the training seed, `episodes` of them) under each condition of
`conditions(cfg)`: the run's own scenario with the condition's overrides, nothing else changed.
The conditions are configuration, so training under one is `samarl train --set` with the same keys:

| condition | overrides |
|---|---|
| packet loss, uniform | `network.loss.uniform` |
| packet loss in bursts (every receiver deaf in spells of 3 beacon cycles on average) | `network.loss.burst` |
| a follower dies (N/4 of them), or the LC-AUV dies, a quarter into the episode | `episode.failed_followers` or `episode.failed_heads`, `episode.fail_at_step` |
| ocean currents: calm, interfered, twice the interfered strength | `world.currents.*` (the presets' values) |
| sonar: measurement noise doubled; detection range halved | `perception.active.noise_scale`, `perception.passive.sigma_bearing_deg`; `perception.active.extra_noise_db`, `perception.passive.max_range_m` |
| network: the ideal one (instant, lossless; the upper bound) | `network.kind = "ideal"` |

"Detection range halved" moves the active sonar's whole detection curve: the extra noise is the
signal excess at half the nominal 50 %-detection range, so P_d = 0.5 falls at half that range
(and the passive sonar's listening range is halved).

Per (policy, seed, condition) the mean over the episodes of: tracking accuracy (the package's
metric: the share of AUV-steps on the ring in the second half, dead AUVs counting as misses),
accuracy of the live AUVs (the same hits over the AUVs still running: the metric once the dead
are left out; every fault here happens before the second half), distance error, collision-steps
and beacon delivery ratio; for the LC-AUV fault also the time until every cluster with a live
member has a live LC-AUV again, in beacon cycles. Over seeds: the mean with a 95 % percentile
bootstrap interval that stays inside the quantity's range (`samarl.experiments.stats.bootstrap_ci`),
and the drop from the nominal condition computed per seed, then summarised the same way.

Each evaluation is written to OUT/robustness/ as it finishes (atomically), so a stopped command
continues where it stopped; OUT/robustness.json holds every number and OUT/robustness.md the table.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from samarl.env.config import ConfigError, ScenarioConfig, load_config
from samarl.experiments.stats import METRIC_BOUNDS

# Goals the table checks (docs/results/robustness.md says why these).
UNIFORM_LOSS_GOAL = (0.3, 0.10)  # at 30 % uniform loss, at most 10 accuracy points lost
HEAD_GOAL_CYCLES = 3.0  # a new LC-AUV within 3 beacon cycles of the old one's death
HEAD_GOAL_DROP = 0.10  # and the live AUVs' accuracy within 10 points of nominal
NOMINAL = "nominal"


@dataclasses.dataclass(frozen=True)
class Condition:
    group: str
    level: str
    overrides: dict[str, Any]

    @property
    def key(self) -> str:
        return f"{self.group}: {self.level}"


def _scale_and_condition(cfg: ScenarioConfig) -> tuple[str, str]:
    scale, _, condition = cfg.name.partition("-")
    if not condition:
        raise ConfigError(
            f"scenario {cfg.name!r} is not a preset name SCALE-CONDITION (e.g. 4v2-calm): "
            "the currents rows need the calm and interfered presets of its scale"
        )
    return scale, condition


def _halved_detection_shift_db(cfg: ScenarioConfig) -> float:
    """Extra noise [dB] that moves the active sonar's 50 %-detection range to half its value."""
    import torch

    from samarl.perception.sonar import signal_excess_db

    active = cfg.perception.active
    se = lambda r: float(signal_excess_db(torch.tensor([r], dtype=torch.float64), active)[0])  # noqa: E731
    lo, hi = 1.0, active.max_range_m
    if se(hi) > 0.0:
        raise ConfigError(f"the active sonar detects past its listening range ({hi} m): no 50 % range to halve")
    for _ in range(60):  # bisection: SE falls with range
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if se(mid) > 0.0 else (lo, mid)
    return se(0.5 * lo)


def conditions(cfg: ScenarioConfig) -> list[Condition]:
    """The table's conditions for a run's scenario `cfg` (a SCALE-CONDITION preset, possibly with
    overrides), the nominal one first."""
    scale, _ = _scale_and_condition(cfg)
    ep = cfg.episode
    fail = {"episode.fail_at_step": ep.max_steps // 4}
    calm = load_config(f"{scale}-calm").world.currents.model_dump()
    interfered = load_config(f"{scale}-interfered").world.currents.model_dump()
    speeds = ("max_speed_m_s", "mean_speed_m_s", "speed_noise_m_s", "vortex_peak_speed_m_s", "gust_speed_m_s")
    doubled = {**interfered, **{k: 2.0 * interfered[k] for k in speeds}}
    currents = lambda values: {f"world.currents.{k}": v for k, v in values.items()}  # noqa: E731
    active, passive = cfg.perception.active, cfg.perception.passive
    followers = max(1, ep.n_auvs // 4)
    return [
        Condition("nominal", NOMINAL, {}),
        *(Condition("packet loss, uniform", f"{p:.0%}", {"network.loss.uniform": p}) for p in (0.1, 0.3, 0.5)),
        *(
            Condition(
                "packet loss in bursts (mean 3 cycles)",
                f"{p:.0%}",
                {"network.loss.burst": p, "network.loss.burst_mean_cycles": 3.0},
            )
            for p in (0.1, 0.3)
        ),
        Condition("a follower dies", f"{followers} of {ep.n_auvs}", {"episode.failed_followers": followers, **fail}),
        Condition("the LC-AUV dies", f"1 of {ep.n_auvs}", {"episode.failed_heads": 1, **fail}),
        Condition("ocean currents", "calm", currents(calm)),
        Condition("ocean currents", "interfered", currents(interfered)),
        Condition("ocean currents", "twice interfered", currents(doubled)),
        Condition(
            "sonar",
            "noise x2",
            {
                "perception.active.noise_scale": 2.0 * active.noise_scale,
                "perception.passive.sigma_bearing_deg": 2.0 * passive.sigma_bearing_deg,
            },
        ),
        Condition(
            "sonar",
            "detection range halved",
            {
                "perception.active.extra_noise_db": active.extra_noise_db + _halved_detection_shift_db(cfg),
                "perception.passive.max_range_m": 0.5 * passive.max_range_m,
            },
        ),
        Condition(
            "network",
            "ideal (upper bound)",
            {"network.kind": "ideal", "network.loss.uniform": 0.0, "network.loss.burst": 0.0},
        ),
    ]


# ---------------------------------------------------------------------------- one evaluation


def head_recovery_cycles(
    roles: np.ndarray, alive: np.ndarray, cluster: np.ndarray, fault_frame: int, dt_s: float, cycle_s: float
) -> np.ndarray:
    """Per world, the beacon cycles from the fault until every cluster with a live member has a live
    LC-AUV again (nan where that never happens in the episode). roles, alive: [T + 1, B, N]
    (frame 0 the reset, frame t after step t); cluster: [N]; fault_frame: the first frame after it."""
    live_head = (roles == 1) & alive  # [T + 1, B, N]
    C = int(cluster.max()) + 1
    onehot = np.eye(C, dtype=bool)[cluster]  # [N, C]
    has_member = np.einsum("tbn,nc->tbc", alive.astype(np.int64), onehot.astype(np.int64)) > 0
    has_head = np.einsum("tbn,nc->tbc", live_head.astype(np.int64), onehot.astype(np.int64)) > 0
    served = (has_head | ~has_member).all(-1)[fault_frame:]  # [T', B]
    first = np.where(served.any(0), served.argmax(0), -1)
    return np.where(first >= 0, first * dt_s / cycle_s, np.nan)


def evaluate_condition(job: dict[str, Any]) -> dict[str, Any]:
    """Evaluate one (policy, seed, condition); returns the per-episode metrics (lists)."""
    import torch

    from samarl.comms.network import cluster_of_agents
    from samarl.experiments.final_eval import baseline_policy, run_final_episodes
    from samarl.experiments.runs import load_policy

    torch.set_num_threads(1)
    cfg = load_config(ScenarioConfig.model_validate(job["scenario"]), job["overrides"])
    if job["run"] is None:
        make_policy = baseline_policy("scripted", job["seed"])
    else:
        algo, _ = load_policy(job["run"])
        make_policy = lambda env: lambda obs: algo.act(obs, None, deterministic=True)  # noqa: E731
    fault = cfg.episode.failed_heads > 0
    metrics, traj = run_final_episodes(
        cfg,
        make_policy,
        episodes=job["episodes"],
        seed=job["eval_seed"],
        record=fault or cfg.episode.failed_followers > 0,
        progress=False,
    )
    n = cfg.episode.n_auvs
    live = np.full(job["episodes"], float(n)) if traj is None else traj["alive"][-1].sum(-1).astype(float)
    out = {name: metrics[name].tolist() for name in ("accuracy", "distance_error_m", "collisions", "delivery_ratio")}
    out["live_accuracy"] = (metrics["accuracy"] * n / np.maximum(live, 1.0)).tolist()
    if fault:
        cluster = cluster_of_agents(n, cfg.network).cpu().numpy()
        out["head_recovery_cycles"] = head_recovery_cycles(
            traj["roles"],
            traj["alive"],
            cluster,
            cfg.episode.fail_at_step + 1,
            cfg.episode.dt_s,
            cfg.network.schedule.cycle_s,
        ).tolist()
    return out


# ---------------------------------------------------------------------------- the table

TABLE_METRICS = (
    "accuracy",
    "live_accuracy",
    "delivery_ratio",
    "distance_error_m",
    "collisions",
    "head_recovery_cycles",
)
"""The metrics of each row; their ranges are stats.METRIC_BOUNDS."""


def _summary(values: Sequence[float], low: float, high: float) -> dict[str, Any]:
    from samarl.experiments.runs import finite_or_none
    from samarl.experiments.stats import bootstrap_ci

    s = bootstrap_ci(values, low, high)
    return {"mean": finite_or_none(s.mean), "low": finite_or_none(s.low), "high": finite_or_none(s.high), "seeds": s.n}


def summarise(per_seed: dict[int, dict[str, dict[str, list[float]]]], conds: Sequence[Condition]) -> dict[str, Any]:
    """per_seed[seed][condition key][metric] = per-episode values -> per condition: each metric's
    mean over seeds (of per-seed means) with its interval, and the accuracy drops from nominal."""
    seed_mean = {
        s: {c: {m: float(np.nanmean(v)) for m, v in metrics.items()} for c, metrics in by_c.items()}
        for s, by_c in per_seed.items()
    }
    out: dict[str, Any] = {}
    for cond in conds:
        row: dict[str, Any] = {}
        for metric in TABLE_METRICS:
            low, high = METRIC_BOUNDS[metric]
            values = [seed_mean[s][cond.key][metric] for s in seed_mean if metric in seed_mean[s][cond.key]]
            if values:
                row[metric] = _summary(values, low, high)
        for metric in ("accuracy", "live_accuracy"):
            drops = [seed_mean[s][NOMINAL_KEY][metric] - seed_mean[s][cond.key][metric] for s in seed_mean]
            row[f"{metric}_drop"] = _summary(drops, -1.0, 1.0)
        if "head_recovery_cycles" in per_seed[next(iter(per_seed))][cond.key]:
            every = [x for s in per_seed for x in per_seed[s][cond.key]["head_recovery_cycles"]]
            row["head_recovery_worst_cycles"] = None if not every or np.isnan(every).any() else float(np.max(every))
        out[cond.key] = row
    return out


NOMINAL_KEY = Condition("nominal", NOMINAL, {}).key


def _cell(entry: dict[str, Any] | None, digits: int = 3) -> str:
    if not entry or entry["mean"] is None:
        return "—"
    if entry["low"] is None:
        return f"{entry['mean']:.{digits}f}"
    return f"{entry['mean']:.{digits}f} [{entry['low']:.{digits}f}, {entry['high']:.{digits}f}]"


def goal_verdicts(rows: dict[str, Any], conds: Sequence[Condition]) -> list[str]:
    """The goals, each met or missed, from one policy's summarised rows."""
    p, limit = UNIFORM_LOSS_GOAL
    uniform = next(c for c in conds if c.overrides.get("network.loss.uniform") == p)
    drop = rows[uniform.key]["accuracy_drop"]["mean"]
    out = [
        f"at {p:.0%} uniform loss the accuracy drops by {drop:.3f} (goal: at most {limit:.2f}): "
        f"{'met' if drop <= limit else 'missed'}"
    ]
    head = next(c for c in conds if c.overrides.get("episode.failed_heads"))
    rec, worst = (
        rows[head.key].get("head_recovery_cycles", {}).get("mean"),
        rows[head.key].get("head_recovery_worst_cycles"),
    )
    live_drop = rows[head.key]["live_accuracy_drop"]["mean"]
    ok = worst is not None and worst <= HEAD_GOAL_CYCLES and live_drop <= HEAD_GOAL_DROP
    rec_text = "no new head in some episode" if worst is None else f"{rec:.2f} cycles on average, {worst:.2f} at worst"
    out.append(
        f"after the LC-AUV dies a new one is in place after {rec_text} (goal: within {HEAD_GOAL_CYCLES:.0f}); "
        f"the live AUVs' accuracy drops by {live_drop:.3f} (goal: at most {HEAD_GOAL_DROP:.2f}): "
        f"{'met' if ok else 'missed'}"
    )
    return out


def markdown(result: dict[str, Any]) -> str:
    lines = [
        "# Robustness under faults and interference",
        "",
        "Generated by `samarl robustness` (samarl.experiments.robustness); do not edit by hand. "
        "Each cell: the mean over seeds of the per-seed means over "
        f"{result['episodes']} unseen worlds, with a 95 % percentile-bootstrap interval over seeds "
        "(inside the quantity's range); the drop is nominal minus the condition, per seed. "
        "Live accuracy leaves the dead AUVs out of the count.",
        "",
    ]
    for block in result["policies"]:
        lines += [
            f"## {block['label']} on {block['scenario']} ({len(block['seeds'])} seeds: "
            f"{', '.join(map(str, block['seeds']))})",
            "",
        ]
        lines += [
            "| condition | level | accuracy | drop | live accuracy | drop | distance error [m] | "
            "collision-steps | delivery ratio |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for cond in block["conditions"]:
            row = block["rows"][cond["key"]]
            lines.append(
                f"| {cond['group']} | {cond['level']} | {_cell(row['accuracy'])} | "
                f"{_cell(row['accuracy_drop'])} | {_cell(row['live_accuracy'])} | "
                f"{_cell(row['live_accuracy_drop'])} | {_cell(row['distance_error_m'], 1)} | "
                f"{_cell(row['collisions'], 1)} | {_cell(row['delivery_ratio'])} |"
            )
        lines += ["", *(f"- {v}" for v in block["goals"]), ""]
    lines += [f"Command: `{result['command']}`", ""]
    return "\n".join(lines)


def _policy_groups(runs: Sequence[str]) -> list[dict[str, Any]]:
    """Learned runs grouped by (algorithm, scenario), then the scripted controller on each
    scenario's seeds. A run trained under faults (`episode.failed_*`) is its own group, evaluated
    on its scenario without them (the conditions add the faults they test)."""
    from samarl.experiments.runs import read_run_json, read_scenario

    groups: dict[tuple[str, str], dict[str, Any]] = {}
    for run in runs:
        meta, trained = read_run_json(run), read_scenario(run)
        cfg = trained.model_copy(update={"episode": trained.episode.without_faults()})  # the nominal world
        label = meta["algorithm"] + (" trained under faults" if trained.episode.has_faults else "")
        key = (label, cfg.model_dump_json())
        group = groups.setdefault(key, {"label": label, "scenario": cfg, "runs": {}})
        seed = meta["trainer"]["seed"]
        if seed in group["runs"]:
            raise ConfigError(
                f"{run} and {group['runs'][seed]} are both {meta['algorithm']} seed {seed} on "
                f"{cfg.name}: give one run per seed"
            )
        group["runs"][seed] = str(run)
    scripted: dict[str, dict[str, Any]] = {}
    for group in groups.values():
        entry = scripted.setdefault(
            group["scenario"].model_dump_json(), {"label": "scripted", "scenario": group["scenario"], "runs": {}}
        )
        entry["runs"].update({s: None for s in group["runs"]})
    return [*groups.values(), *scripted.values()]


def robustness(
    runs: Sequence[str], out: str | os.PathLike, *, episodes: int = 20, workers: int = 1, command: str = ""
) -> dict[str, Any]:
    from samarl.experiments.final_eval import final_eval_seed
    from samarl.experiments.runs import read_json, write_json_atomic, write_text_atomic

    if not runs:
        raise ConfigError("samarl robustness needs at least one trained run directory")
    out = Path(out)
    groups = _policy_groups(runs)
    jobs = []
    for group in groups:
        cfg = group["scenario"]
        group["conditions"] = conditions(cfg)
        for seed, run in sorted(group["runs"].items()):
            for cond in group["conditions"]:
                name = re.sub(r"[^a-z0-9]+", "-", f"{group['label']} {cfg.name} s{seed} {cond.key}".lower()) + ".json"
                jobs.append(
                    {
                        "run": run,
                        "seed": seed,
                        "eval_seed": final_eval_seed(seed),
                        "episodes": episodes,
                        "scenario": cfg.model_dump(mode="json"),
                        "overrides": cond.overrides,
                        "path": str(out / "robustness" / name),
                        "group": id(group),
                        "key": cond.key,
                    }
                )
    todo = [j for j in jobs if not _done(j)]
    (out / "robustness").mkdir(parents=True, exist_ok=True)
    print(f"robustness: {len(jobs)} evaluations ({len(jobs) - len(todo)} already done), {workers} worker(s)")
    if todo:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(workers) if workers > 1 else _Serial() as pool:
            for k, (job, result) in enumerate(zip(todo, pool.imap(evaluate_condition, todo, chunksize=1))):
                write_json_atomic(job["path"], {"job": _record(job), "metrics": result})
                print(
                    f"  [{k + 1}/{len(todo)}] {Path(job['path']).name}: {job['key']}: accuracy "
                    f"{np.nanmean(result['accuracy']):.3f}",
                    flush=True,
                )
    blocks = []
    for group in groups:
        per_seed: dict[int, dict[str, dict[str, list[float]]]] = {}
        for job in (j for j in jobs if j["group"] == id(group)):
            per_seed.setdefault(job["seed"], {})[job["key"]] = read_json(job["path"])["metrics"]
        rows = summarise(per_seed, group["conditions"])
        blocks.append(
            {
                "label": group["label"],
                "scenario": group["scenario"].name,
                "seeds": sorted(per_seed),
                "runs": {str(s): r for s, r in group["runs"].items()},
                "conditions": [
                    {"key": c.key, "group": c.group, "level": c.level, "overrides": c.overrides}
                    for c in group["conditions"]
                ],
                "rows": rows,
                "goals": goal_verdicts(rows, group["conditions"]),
            }
        )
    result = {"episodes": episodes, "command": command, "policies": blocks}
    write_json_atomic(out / "robustness.json", result)
    write_text_atomic(out / "robustness.md", markdown(result))
    return result


def _record(job: dict[str, Any]) -> dict[str, Any]:
    """What identifies an evaluation in its file: the policy, the seed, the condition and its overrides."""
    return {
        "run": job["run"],
        "seed": job["seed"],
        "key": job["key"],
        "overrides": job["overrides"],
        "episodes": job["episodes"],
        "eval_seed": job["eval_seed"],
    }


def _done(job: dict[str, Any]) -> bool:
    """Whether the job's file holds this very evaluation (a file of other settings is redone)."""
    from samarl.experiments.runs import read_json

    path = Path(job["path"])
    return path.exists() and read_json(path).get("job") == _record(job)


class _Serial:
    """The pool's interface in this process (one worker)."""

    def __enter__(self) -> "_Serial":
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    @staticmethod
    def imap(fn, items, chunksize: int = 1):
        return map(fn, items)
