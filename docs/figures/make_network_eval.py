"""Measured tables of docs/communication.md: the scripted controller over the acoustic beacon
network against the ideal network, the traffic the acoustic network carried, and its bits against a
naive all-to-all broadcast of the same reports and the modem's capacity.

Run from the repository root: ``python docs/figures/make_network_eval.py`` (several minutes on
two cores). Each cell is what ``samarl evaluate --preset P --policy scripted --episodes 20
--seed 1000 --set network.kind=K`` reports (the same environment, seed and policy), and the
acoustic runs' traffic is read from the network's own accounting at the end of the episodes.
"""

from __future__ import annotations

import pathlib
import re
import sys

import torch

from samarl.comms.acoustic import LINK_CLASSES
from samarl.env.factory import make_env
from samarl.env.scripted import ScriptedController
from samarl.experiments.evaluate import run_episodes
from samarl.experiments.stats import mean_ci

DOC = pathlib.Path(__file__).resolve().parent.parent / "communication.md"
PRESETS = ("4v2-calm", "4v2-interfered", "12v4-calm", "12v4-interfered")
EPISODES, SEED = 20, 1000


def evaluate(preset: str, kind: str):
    env = make_env(preset, num_envs=EPISODES, seed=SEED, overrides={"network.kind": kind})
    metrics, _ = run_episodes(env, ScriptedController.for_env(env), seed=SEED)
    return env, metrics


def cell(values) -> str:
    s = mean_ci(values)
    return f"{s.mean:.3f} ± {s.half_width:.3f}"


def main() -> None:
    torch.set_num_threads(1)
    accuracy = [
        "| preset | accuracy, ideal | accuracy, acoustic | coverage, ideal | coverage, acoustic | delivery ratio (acoustic) | bits per AUV per s (acoustic) |",
        "|---|---|---|---|---|---|---|",
    ]
    bits = [
        "| preset | beacons: bits per AUV per s | naive all-to-all: bits per AUV per s | beacons: share of the modem | naive: share of the modem |",
        "|---|---|---|---|---|",
    ]
    delivery = [
        "| preset | " + " | ".join(LINK_CLASSES) + " | mean latency to the addressee [s] |",
        "|---|" + "---|" * (len(LINK_CLASSES) + 1),
    ]
    for preset in PRESETS:
        _, ideal = evaluate(preset, "ideal")
        env, acoustic = evaluate(preset, "acoustic")
        accuracy.append(
            f"| {preset} | {cell(ideal['accuracy'])} | {cell(acoustic['accuracy'])} | {cell(ideal['coverage'])} | "
            f"{cell(acoustic['coverage'])} | {cell(acoustic['delivery_ratio'])} | {cell(acoustic['bits_per_auv_s'])} |"
        )
        bits.append(
            f"| {preset} | {cell(acoustic['bits_per_auv_s'])} | {cell(acoustic['naive_bits_per_auv_s'])} | "
            f"{cell(acoustic['load_share'])} | {cell(acoustic['naive_load_share'])} |"
        )
        traffic = env.network.traffic()
        tally = env.network.state.tally.sum(0)  # [classes, 4]
        addressed = [i for i, name in enumerate(LINK_CLASSES) if name != "Loc_Reply overheard"]
        latency = float(tally[addressed, 3].sum() / tally[addressed, 2].sum())
        delivery.append(
            f"| {preset} | " + " | ".join(
                f"{t['delivery_ratio']:.1%} (n={t['expected']:.0f}; {t['shadowed_share']:.1%} / {t['overlapped_share']:.1%})"
                for t in (traffic[name] for name in LINK_CLASSES)
            ) + f" | {latency:.3f} |"
        )
        print(accuracy[-1], file=sys.stderr, flush=True)
    text = DOC.read_text()
    for name, body in (("network-accuracy", accuracy), ("network-bits", bits), ("network-delivery", delivery)):
        pattern = re.compile(rf"(<!-- BEGIN measured: {name} -->\n).*?(<!-- END measured: {name} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"docs/communication.md has no measured section {name!r}")
        text = pattern.sub(lambda m, body=body: m.group(1) + "\n".join(body) + "\n" + m.group(2), text)
    DOC.write_text(text)


if __name__ == "__main__":
    main()
