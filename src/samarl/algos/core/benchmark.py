"""Microbenchmark: E critics as one ensemble call against E separate modules.

    python -m samarl.algos.core.benchmark            # one thread, prints a table

Each case times one critic update (forward, MSE loss, backward, Adam step) on random data, as
the median over repeated trials:

- `mlp`: centralised MLP critics on [batch * N, in] rows (MATD3's twin critics: E = 2;
  SA-MARL's twin x dual-path: E = 4);
- `relational`: per-agent encoder -> topology-masked attention -> Q head, over N agents
  (SA-MARL's critic shape), E = 4.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Callable

import torch
from torch import nn

from samarl.algos.core.networks import MLP, EnsembleMLP, RelationalEncoder


def _compare_ms(
    step_a: Callable[[], None], step_b: Callable[[], None], repeats: int, trials: int
) -> tuple[float, float]:
    """Median ms per call of a and of b; their trials alternate, so load from other processes
    falls on both alike."""
    for step in (step_a, step_b):
        for _ in range(max(3, repeats // 5)):
            step()
    samples: tuple[list[float], list[float]] = ([], [])
    for _ in range(trials):
        for step, out in zip((step_a, step_b), samples):
            start = time.perf_counter()
            for _ in range(repeats):
                step()
            out.append((time.perf_counter() - start) / repeats * 1e3)
    return statistics.median(samples[0]), statistics.median(samples[1])


def _update_step(params, forward: Callable[[], torch.Tensor], target: torch.Tensor) -> Callable[[], None]:
    optim = torch.optim.Adam(params, lr=1e-4)

    def step() -> None:
        loss = ((forward() - target) ** 2).mean()
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()

    return step


def bench_mlp(members: int, rows: int, in_dim: int, width: int, repeats: int, trials: int) -> tuple[float, float]:
    x = torch.randn(rows, in_dim)
    target = torch.randn(members, rows, 1)
    ens = EnsembleMLP(members, in_dim, 1, (width, width))
    separate = nn.ModuleList(MLP(in_dim, 1, (width, width)) for _ in range(members))
    return _compare_ms(
        _update_step(ens.parameters(), lambda: ens.forward_shared(x), target),
        _update_step(separate.parameters(), lambda: torch.stack([m(x) for m in separate]), target),
        repeats,
        trials,
    )


class _RelationalCritics(nn.Module):
    """E relational critics: encoder MLP -> masked attention -> head on [z_i, m_i]."""

    def __init__(self, members: int, in_dim: int, width: int, heads: int) -> None:
        super().__init__()
        self.encoder = EnsembleMLP(members, in_dim, width, (width,))
        self.attention = RelationalEncoder(width, heads, members)
        self.head = EnsembleMLP(members, 2 * width, 1, (width,))

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        z = self.encoder.forward_shared(x)  # [E, B, N, W]
        m = self.attention(z, mask)  # [E, B, N, W]
        return self.head(torch.cat([z, m], dim=-1))  # [E, B, N, 1]


def bench_relational(
    members: int, batch: int, n_agents: int, in_dim: int, width: int, repeats: int, trials: int
) -> tuple[float, float]:
    x = torch.randn(batch, n_agents, in_dim)
    mask = torch.rand(batch, n_agents, n_agents) < 0.7
    target = torch.randn(members, batch, n_agents, 1)
    ens = _RelationalCritics(members, in_dim, width, heads=4)
    separate = nn.ModuleList(_RelationalCritics(1, in_dim, width, heads=4) for _ in range(members))
    return _compare_ms(
        _update_step(ens.parameters(), lambda: ens(x, mask), target),
        _update_step(separate.parameters(), lambda: torch.cat([c(x, mask) for c in separate]), target),
        repeats,
        trials,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--trials", type=int, default=7)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {args.threads} thread(s); ms per critic update, median of {args.trials} trials")
    print(f"{'case':58s} {'ensemble':>9s} {'separate':>9s} {'separate/ensemble':>18s}")
    cases = [
        (
            "mlp  E=2 (MATD3 twin)  3 agents batch 64, in 63, w 64",
            lambda: bench_mlp(2, 64 * 3, 63, 64, 100, args.trials),
        ),
        (
            "mlp  E=2 (MATD3 twin)  3 agents batch 1024, in 63, w 64",
            lambda: bench_mlp(2, 1024 * 3, 63, 64, 20, args.trials),
        ),
        (
            "mlp  E=2 (MATD3 twin) 12 agents batch 256, in 300, w 128",
            lambda: bench_mlp(2, 256 * 12, 300, 128, 10, args.trials),
        ),
        (
            "mlp  E=4 (twin x dual) 12 agents batch 256, in 300, w 128",
            lambda: bench_mlp(4, 256 * 12, 300, 128, 10, args.trials),
        ),
        (
            "attn E=4 (twin x dual)  4 agents batch 64, in 64, w 64",
            lambda: bench_relational(4, 64, 4, 64, 64, 50, args.trials),
        ),
        (
            "attn E=4 (twin x dual) 12 agents batch 256, in 64, w 64",
            lambda: bench_relational(4, 256, 12, 64, 64, 10, args.trials),
        ),
        (
            "attn E=4 (twin x dual) 12 agents batch 256, in 64, w 128",
            lambda: bench_relational(4, 256, 12, 64, 128, 5, args.trials),
        ),
    ]
    for label, run in cases:
        t_ens, t_sep = run()
        print(f"{label:58s} {t_ens:9.2f} {t_sep:9.2f} {t_sep / t_ens:18.2f}")


if __name__ == "__main__":
    main()
