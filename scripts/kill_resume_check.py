"""Train every algorithm on a preset from the command line, kill each run, resume it, and check it.

For each algorithm: start `samarl train` with frequent checkpoints, wait until the first
checkpoint is on disk, kill the process with SIGKILL (no chance to clean up), start the same
command again with `--resume`, and check that the resumed run reached its budget, that the
episode log has no episode twice and that the final evaluation is the last line of `eval.jsonl`.

    python scripts/kill_resume_check.py                       # all eight algorithms, 4v2-calm
    python scripts/kill_resume_check.py --algos maddpg,mappo --out out/kill-resume

The budgets are tiny (episodes of 50 steps): this shows the mechanics, not learning.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from samarl.algos.registry import ALGORITHMS

# Small replay buffers for the off-policy algorithms so that a run allocates megabytes, not GBs;
# the on-policy ones (MAPPO, MA-A3C) have no buffer_size.
OFF_POLICY_SET = ["--algo-set", "buffer_size=5000", "--algo-set", "batch_size=64"]
ON_POLICY = {"mappo", "maa3c"}


def command(algo: str, preset: str, steps: int, run_dir: Path, resume: bool) -> list[str]:
    cmd = [
        sys.executable,
        "-m",
        "samarl.cli",
        "train",
        "--algo",
        algo,
        "--preset",
        preset,
        "--steps",
        str(steps),
        "--num-envs",
        "4",
        "--eval-episodes",
        "2",
        "--run-dir",
        str(run_dir),
        "--set",
        "episode.max_steps=50",
        "--trainer-set",
        f"checkpoint_interval={steps // 4}",
        "--trainer-set",
        f"eval_interval={steps // 2}",
    ]
    if algo not in ON_POLICY:
        cmd += OFF_POLICY_SET + ["--trainer-set", f"warmup_steps={steps // 8}"]
    if algo == "maa3c":
        cmd += ["--algo-set", "num_workers=1"]
    return cmd + (["--resume"] if resume else [])


def check_one(algo: str, preset: str, steps: int, out: Path, timeout_s: float) -> dict:
    run_dir = out / algo
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    log = open(out / f"{algo}.log", "w")
    first = subprocess.Popen(
        command(algo, preset, steps, run_dir, resume=False), stdout=log, stderr=subprocess.STDOUT, env=env
    )
    start = time.monotonic()
    checkpoint = run_dir / "checkpoint.pt"
    while not checkpoint.exists() and first.poll() is None and time.monotonic() - start < timeout_s:
        time.sleep(0.2)
    if first.poll() is not None:
        return {
            "algo": algo,
            "ok": False,
            "why": f"the first run ended (rc {first.returncode}) before it could be killed",
        }
    if not checkpoint.exists():
        first.kill()
        return {"algo": algo, "ok": False, "why": f"no checkpoint after {timeout_s:.0f} s"}
    first.send_signal(signal.SIGKILL)
    first.wait()
    log_at_kill = run_dir / "episodes.jsonl"
    lines_at_kill = len(log_at_kill.read_text().splitlines()) if log_at_kill.exists() else 0
    resumed = subprocess.run(
        command(algo, preset, steps, run_dir, resume=True),
        stdout=log,
        stderr=subprocess.STDOUT,
        env=env,
        timeout=timeout_s,
    )
    log.close()
    if resumed.returncode != 0:
        return {"algo": algo, "ok": False, "why": f"resume failed with rc {resumed.returncode}; see {algo}.log"}
    episodes = [json.loads(line) for line in run_dir.joinpath("episodes.jsonl").read_text().splitlines() if line]
    evals = [json.loads(line) for line in run_dir.joinpath("eval.jsonl").read_text().splitlines() if line]
    ids = [e["episode"] for e in episodes]
    problems = []
    if len(ids) != len(set(ids)):
        problems.append("an episode is logged twice")
    if not evals or evals[-1]["env_step"] < steps:
        problems.append(f"the last evaluation is at {evals[-1]['env_step'] if evals else None}, not the budget {steps}")
    return {
        "algo": algo,
        "ok": not problems,
        "why": "; ".join(problems) or "resumed and completed",
        "episode_lines_at_kill": lines_at_kill,
        "episodes": len(ids),
        "evaluations": [e["env_step"] for e in evals],
        "seconds": round(time.monotonic() - start, 1),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algos", default=",".join(ALGORITHMS), help="comma-separated algorithm names")
    p.add_argument("--preset", default="4v2-calm")
    p.add_argument("--steps", type=int, default=1600, help="env steps per run")
    p.add_argument("--out", default="out/kill-resume")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds allowed per phase")
    args = p.parse_args()
    algos = [a for a in args.algos.split(",") if a]
    unknown = [a for a in algos if a not in ALGORITHMS]
    if unknown:
        p.error(f"unknown algorithms {unknown}; allowed: {sorted(ALGORITHMS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for algo in algos:
        res = check_one(algo, args.preset, args.steps, out, args.timeout)
        results.append(res)
        print(json.dumps(res), flush=True)
    (out / "summary.json").write_text(json.dumps(results, indent=2))
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
