"""`samarl summarize SWEEP --out DIR`: a sweep's run directories reduced to what `samarl report`
reads, small enough to commit, so the report can be regenerated from the repository alone.

For every run DIR/ALGO/PRESET/seedS/ it keeps

    run.json, scenario.json, eval.jsonl, eval_final.json   as they are (a few tens of kB), but
                                                            run.json's trainer.run_dir relative to
                                                            the sweep (no path of the machine)
    returns.npz                                             the training episodes' returns in
                                                            episode order ("returns"),
                                                            instead of episodes.jsonl (MBs)
    trajectories.npz                                        only for the run the report draws
                                                            each scale's 3-D snapshot from

and drops the checkpoint, the TensorBoard events and the per-episode log. The references
(DIR/_reference/POLICY/PRESET[/seedS]/eval_final.json) and DIR/sweep.json are copied. Every file is
written atomically; a second call rewrites the summaries of the runs that changed since. With
`complete_only` (`--complete-only`) the runs still training (no eval_final.json) are left out, so
a sweep in progress can be committed with the seeds it has finished.
`samarl.experiments.sweep_reader` reads returns.npz where episodes.jsonl is absent.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from samarl.experiments.files import write_json_atomic, write_npz_atomic
from samarl.experiments.sweep_reader import PAPER_SCALES, RETURNS_NPZ, ReportError, load_sweep

KEPT = ("run.json", "scenario.json", "eval.jsonl", "eval_final.json")


def _copy_atomic(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def summarize(sweep_dir: str | os.PathLike, out: str | os.PathLike, complete_only: bool = False) -> list[Path]:
    """Write the summaries of every run under `sweep_dir` to `out` (only the complete ones with
    `complete_only`); returns the run folders written."""
    from samarl.experiments.report import snapshot_run  # the report's choice of snapshot run

    root, out = Path(sweep_dir), Path(out)
    if out.resolve() == root.resolve():
        raise ReportError(f"{out}: the summaries must go to another folder than the sweep itself")
    sweep = load_sweep(root, skip=out)
    if complete_only:
        sweep.runs = [r for r in sweep.runs if r.final is not None]
    drawn = {r.path for scale in PAPER_SCALES if (r := snapshot_run(sweep, scale)) is not None}
    written = []
    for run in sweep.runs:
        dst = out / run.path.relative_to(root)
        for name in KEPT:
            if name == "run.json":
                meta = json.loads(json.dumps(run.meta))  # a copy
                meta.setdefault("trainer", {})["run_dir"] = run.path.relative_to(root).as_posix()
                dst.mkdir(parents=True, exist_ok=True)
                write_json_atomic(dst / name, meta)
            elif (run.path / name).exists():
                _copy_atomic(run.path / name, dst / name)
        write_npz_atomic(dst / RETURNS_NPZ, {"returns": np.asarray(run.returns, dtype=np.float64)})
        if run.path in drawn:
            _copy_atomic(run.path / "trajectories.npz", dst / "trajectories.npz")
        written.append(dst)
    for ref in sweep.references:
        _copy_atomic(ref.path, out / ref.path.relative_to(root))
    if (root / "sweep.json").exists():
        _copy_atomic(root / "sweep.json", out / "sweep.json")
    return written


__all__ = ["summarize", "KEPT"]
