"""The evaluation metrics of docs/environment.md: Metrics, in one module used by every evaluation.

Tracking accuracy (fixed definition, never tuned): over the second half of each episode
(steps t >= floor(T/2) of an episode of T = `max_steps` steps), for every AUV i and its assigned
target j, a hit when |d_ij - d_target| <= 0.25 d_target. Accuracy = hits / (steps x AUVs). The
denominator always counts all AUVs and all steps of the second half, so an AUV that died or an
episode that ended early scores misses, never a better ratio.

Beside it: target coverage (share of second-half steps in which a target has an AUV within
2 d_target, averaged over targets), mean |d - d_target| over the second half, minimum spacing
between live AUVs over the episode, collisions per episode, beacon delivery ratio and bits per
AUV per second.

The bits are compared, as the accounting of docs/communication.md does, with the modem's capacity and with a naive
all-to-all state broadcast of the same information (`samarl.comms.network.naive_broadcast_bits`:
every live AUV sending its state and detection to every other, one addressed packet each, once
per beacon cycle): `naive_bits_per_auv_s` is that scheme's rate for the same episode, and
`load_share` / `naive_load_share` are the AUVs' bits per second, all AUVs together, over the
modem's bit rate (the band they share; the USV-GC's own Glo_Requests are not counted in either).
"""

from __future__ import annotations

import dataclasses

import torch

from samarl.tensorstate import TensorState

HIT_TOLERANCE = 0.25  # share of d_target (docs/environment.md: Metrics)
COVERAGE_RANGE = 2.0  # multiple of d_target (docs/environment.md: Metrics)


def second_half_start(max_steps: int) -> int:
    return max_steps // 2


def tracking_accuracy(dist_m: torch.Tensor, d_target_m: float, max_steps: int | None = None) -> torch.Tensor:
    """Accuracy of whole trajectories. dist_m: [..., T, N] distance of each AUV to its target.

    `max_steps` is the planned episode length (default: T); steps missing from a shorter
    trajectory count as misses.
    """
    T = dist_m.shape[-2]
    max_steps = T if max_steps is None else max_steps
    start = second_half_start(max_steps)
    hits = ((dist_m[..., start:, :] - d_target_m).abs() <= HIT_TOLERANCE * d_target_m).float()
    return hits.sum((-1, -2)) / float((max_steps - start) * dist_m.shape[-1])


def target_coverage(target_dist_m: torch.Tensor, d_target_m: float, max_steps: int | None = None) -> torch.Tensor:
    """target_dist_m: [..., T, M] distance from each target to its nearest live AUV."""
    T = target_dist_m.shape[-2]
    max_steps = T if max_steps is None else max_steps
    start = second_half_start(max_steps)
    covered = (target_dist_m[..., start:, :] <= COVERAGE_RANGE * d_target_m).float()
    return covered.sum((-1, -2)) / float((max_steps - start) * target_dist_m.shape[-1])


@dataclasses.dataclass
class MetricState(TensorState):
    """Running sums of the episode in progress, one row per environment."""

    hits: torch.Tensor  # [B]
    covered: torch.Tensor  # [B]
    dist_err_sum: torch.Tensor  # [B]
    dist_err_count: torch.Tensor  # [B]
    min_spacing: torch.Tensor  # [B]
    collisions: torch.Tensor  # [B]
    episode_return: torch.Tensor  # [B] summed over steps, mean over agents
    components: torch.Tensor  # [B, C] summed over steps, mean over agents
    bits_sent: torch.Tensor  # [B]
    naive_bits: torch.Tensor  # [B] what a naive all-to-all broadcast of the same reports would send
    delivered: torch.Tensor  # [B]
    expected: torch.Tensor  # [B]
    steps: torch.Tensor  # [B]

    @classmethod
    def zeros(cls, num_envs: int, n_components: int, device: torch.device) -> "MetricState":
        z = lambda: torch.zeros(num_envs, device=device)  # noqa: E731
        return cls(
            hits=z(),
            covered=z(),
            dist_err_sum=z(),
            dist_err_count=z(),
            min_spacing=torch.full((num_envs,), float("inf"), device=device),
            collisions=z(),
            episode_return=z(),
            components=torch.zeros(num_envs, n_components, device=device),
            bits_sent=z(),
            naive_bits=z(),
            delivered=z(),
            expected=z(),
            steps=z(),
        )


class MetricTracker:
    """Accumulates the metrics of B episodes in progress and reports those that finish."""

    def __init__(
        self,
        num_envs: int,
        n_agents: int,
        n_targets: int,
        component_names: tuple[str, ...],
        d_target_m: float,
        max_steps: int,
        dt_s: float,
        device: torch.device,
        capacity_bps: float,
    ):
        if not capacity_bps > 0:
            raise ValueError(f"capacity_bps={capacity_bps} must be positive (the modem's bit rate)")
        self.n_agents, self.n_targets = n_agents, n_targets
        self.capacity_bps = float(capacity_bps)
        self.component_names = component_names
        self.d_target_m, self.max_steps, self.dt_s = d_target_m, max_steps, dt_s
        self.start = second_half_start(max_steps)
        self.state = MetricState.zeros(num_envs, len(component_names), device)

    def reset(self, env_ids: torch.Tensor) -> None:
        fresh = MetricState.zeros(len(env_ids), len(self.component_names), self.state.hits.device)
        self.state.assign_(env_ids, fresh)

    def update(
        self,
        step_index: torch.Tensor,
        dist_m: torch.Tensor,
        target_nearest_m: torch.Tensor,
        min_spacing_m: torch.Tensor,
        collided: torch.Tensor,
        reward: torch.Tensor,
        components: torch.Tensor,
        bits_sent: torch.Tensor,
        delivered: torch.Tensor,
        expected: torch.Tensor,
        naive_bits: torch.Tensor,
    ) -> None:
        """step_index [B] (0-based index of the step just taken); dist_m [B, N] (inf for dead AUVs);
        target_nearest_m [B, M]; min_spacing_m [B]; collided [B, N]; reward [B, N];
        components [B, N, C]; bits_sent [B] total bits this step; delivered / expected [B] packets;
        naive_bits [B] the bits a naive all-to-all broadcast of the same reports needs this step."""
        s = self.state
        second = (step_index >= self.start).float()  # [B]
        err = (dist_m - self.d_target_m).abs()
        finite = torch.isfinite(err)
        s.hits += second * (err <= HIT_TOLERANCE * self.d_target_m).float().sum(-1)
        s.covered += second * (target_nearest_m <= COVERAGE_RANGE * self.d_target_m).float().sum(-1)
        s.dist_err_sum += second * torch.where(finite, err, torch.zeros_like(err)).sum(-1)
        s.dist_err_count += second * finite.float().sum(-1)
        s.min_spacing = torch.minimum(s.min_spacing, min_spacing_m)
        s.collisions += collided.float().sum(-1)
        s.episode_return += reward.mean(-1)
        s.components += components.mean(1)
        s.bits_sent += bits_sent
        s.naive_bits += naive_bits
        s.delivered += delivered
        s.expected += expected
        s.steps += 1.0

    def summarize(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        """Metrics of the episodes of `env_ids` as they stand, each a tensor [k]."""
        s = self.state.select(env_ids)
        half = float(self.max_steps - self.start)
        out = {
            "accuracy": s.hits / (half * self.n_agents),
            "coverage": s.covered / (half * self.n_targets),
            "distance_error_m": s.dist_err_sum / s.dist_err_count.clamp(min=1.0),
            "min_spacing_m": s.min_spacing,
            "collisions": s.collisions,
            "return": s.episode_return,
            "length": s.steps,
            "bits_per_auv_s": s.bits_sent / (s.steps.clamp(min=1.0) * self.dt_s * self.n_agents),
            "naive_bits_per_auv_s": s.naive_bits / (s.steps.clamp(min=1.0) * self.dt_s * self.n_agents),
            "load_share": s.bits_sent / (s.steps.clamp(min=1.0) * self.dt_s * self.capacity_bps),
            "naive_load_share": s.naive_bits / (s.steps.clamp(min=1.0) * self.dt_s * self.capacity_bps),
            "delivery_ratio": torch.where(
                s.expected > 0, s.delivered / s.expected.clamp(min=1.0), torch.ones_like(s.expected)
            ),
        }
        for k, name in enumerate(self.component_names):
            out[f"reward_{name}"] = s.components[:, k]
        return out
