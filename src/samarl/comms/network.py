"""The network component: the only way information about teammates and targets reaches an AUV.

The environment hands the network what every node knows of itself this step (its own position
estimate, its detections as information-form measurements, the cluster head's task decision)
and gets back what every node has *received*: a neighbour table with ages, the others'
measurements of its assigned target, the task it last heard, the communication topology and the
cluster head's reception mask. Implementations decide delay, loss and capacity.

`IdealNetwork` is instant and lossless: the honest upper bound for ablations.
`samarl.comms.acoustic.AcousticNetwork` is the beacon network over the acoustic channel.
Both report, beside what they carried, the bits a naive all-to-all state broadcast of the same
information would need (`naive_broadcast_bits`), for the accounting.
"""

from __future__ import annotations

import abc
import dataclasses

from typing import TYPE_CHECKING

import torch

from samarl.comms.beacons import BeaconType, bit_length
from samarl.comms.config import NetworkConfig
from samarl.comms.roles import HEAD, role_of_agents
from samarl.tensorstate import TensorState

if TYPE_CHECKING:
    from samarl.world.obstacles import Obstacles


@dataclasses.dataclass
class NetworkInput:
    """What the nodes transmit this step (shapes: B envs, N AUVs, M targets, C clusters)."""

    time_s: torch.Tensor  # [B] mission clock at the end of this step
    pos_est: torch.Tensor  # [B, N, 3] each AUV's own position estimate
    vel_est: torch.Tensor  # [B, N, 3] its velocity over ground estimate
    true_pos: torch.Tensor  # [B, N, 3] for the channel's geometry only
    alive: torch.Tensor  # [B, N] bool
    det_target: torch.Tensor  # [B, N] long, the target each AUV pinged (its assigned one)
    det_info: torch.Tensor  # [B, N, 3, 3] information matrix R^-1 of that detection (world frame)
    det_info_vec: torch.Tensor  # [B, N, 3] information vector R^-1 z
    det_valid: torch.Tensor  # [B, N] bool, the ping detected it
    det_rel_pos: torch.Tensor  # [B, N, 3] measured target position minus own position estimate
    head_assignment: torch.Tensor  # [B, N] long, the cluster head's current Local_task decision (target)
    head_ring_slot: torch.Tensor  # [B, N] long, its ring slot in that decision
    head_ring_group: torch.Tensor  # [B, N] long, AUVs on the same target in that decision
    head_ring_phase: torch.Tensor  # [B, M] the heads' ring phase of every target: bearing of slot 0 [rad]
    head_est_pos: torch.Tensor  # [B, M, 3] the heads' fused estimate of every target (Loc_Request)
    head_est_vel: torch.Tensor  # [B, M, 3]
    head_est_std: torch.Tensor  # [B, M] its 1-sigma position uncertainty [m]
    head_est_age_s: torch.Tensor  # [B, M] time since its last measurement [s]
    instant_reward: torch.Tensor  # [B, N] each AUV's reward of the last step (Loc_Reply)
    error_flags: torch.Tensor  # [B, N] int32 its Error_flag bits of the last step (Loc_Reply)
    obstacles: "Obstacles | None" = None  # shadowing of the acoustic paths


@dataclasses.dataclass
class NetworkOutput:
    """What the nodes have received, as of the end of this step. Valid until the next `exchange`,
    and read-only: a table the same for every receiver may be an expanded view (the ideal network's)."""

    neighbor_pos: torch.Tensor  # [B, N, N, 3] i's last received position of j
    neighbor_vel: torch.Tensor  # [B, N, N, 3]
    neighbor_age_s: torch.Tensor  # [B, N, N] age of that information
    neighbor_known: torch.Tensor  # [B, N, N] bool, i has ever heard j (and j is not i)
    target_info: torch.Tensor  # [B, N, 3, 3] others' information on i's assigned target, received now
    target_info_vec: torch.Tensor  # [B, N, 3]
    target_info_valid: torch.Tensor  # [B, N] bool
    assignment: torch.Tensor  # [B, N] long, the Local_task (target) each AUV acts on
    ring_slot: torch.Tensor  # [B, N] long, its ring slot from that Local_task
    ring_group: torch.Tensor  # [B, N] long, AUVs on its target in that Local_task
    ring_phase: torch.Tensor  # [B, N] the ring phase of its target in that Local_task [rad]
    task_pos: torch.Tensor  # [B, N, 3] the head's fused estimate of that target, as received
    task_std: torch.Tensor  # [B, N] its 1-sigma position uncertainty [m]
    topology: torch.Tensor  # [B, N, N] bool, i received from j this step (diagonal True)
    reception: torch.Tensor  # [B, N] bool, the cluster head received i's report this step
    bits_sent: torch.Tensor  # [B, N] bits transmitted by each AUV this step
    roles: torch.Tensor  # [B, N] long, 1 for the LC-AUVs, 0 for followers (comms.roles)
    replan: torch.Tensor  # [B] bool, a head changed or its view of the members did: re-run the allocation
    delivered: torch.Tensor  # [B] packets that reached their addressee, of those sent this step
    expected: torch.Tensor  # [B] packets sent this step to a live addressee
    naive_bits: torch.Tensor  # [B] bits a naive all-to-all broadcast of the same reports needs per step


@dataclasses.dataclass
class HeadView:
    """What the cluster heads know, for their task allocation (shapes as in NetworkInput)."""

    member_pos: torch.Tensor  # [B, N, 3] AUV i's position as known by the head of its cluster
    member_age_s: torch.Tensor  # [B, N] age of that knowledge
    member_alive: torch.Tensor  # [B, N] bool, the head believes i alive (heard recently, or i is the head)
    head_of_target: torch.Tensor  # [B, M] long, the head of each target's cluster
    fix_pos: torch.Tensor  # [B, M, 3] that head's latest received fix of the target (followers' detections)
    fix_var: torch.Tensor  # [B, M] its variance per axis [m^2]
    fix_age_s: torch.Tensor  # [B, M] its age, inf when the head has never received one


def naive_broadcast_bits(alive: torch.Tensor, det_valid: torch.Tensor, cycle_s: float, dt_s: float) -> torch.Tensor:
    """Bits per policy step of a naive all-to-all state broadcast of the same information, [B].

    Every live AUV sends its state and its detection (a Loc_Reply, with the detection when it has
    one: the codec's 224 or 176 bits) to every other live AUV, one addressed packet each, once per
    beacon cycle, the rate at which the beacon scheme's Loc_Replies carry the same reports; a
    policy step of dt_s carries dt_s / cycle_s of a cycle. alive, det_valid: [B, N] bool.
    """
    with_det = bit_length(BeaconType.LOC_REPLY, has_detection=1)
    without = bit_length(BeaconType.LOC_REPLY, has_detection=0)
    bits = torch.where(det_valid, float(with_det), float(without)) * alive  # [B, N] one packet each
    others = (alive.sum(-1) - 1).clamp(min=0).float()  # [B] its addressees
    return bits.sum(-1) * others * (dt_s / cycle_s)


def cluster_of_agents(n_agents: int, cfg: NetworkConfig) -> torch.Tensor:
    """Contiguous balanced clusters: one cluster up to max_cluster_size AUVs, else ceil(N/size)."""
    k = cfg.max_cluster_size
    n_clusters = 1 if n_agents <= k else -(-n_agents // k)
    return torch.arange(n_agents) * n_clusters // n_agents  # [N] cluster index


def cluster_of_targets(n_targets: int, n_clusters: int) -> torch.Tensor:
    """Targets split into contiguous blocks, one block per cluster (the USV's mission split)."""
    return torch.arange(n_targets) * n_clusters // n_targets  # [M]


class Network(abc.ABC):
    """Interface of a network implementation. State lives in `self.state` (a TensorState or None)."""

    state: TensorState | None = None

    def __init__(
        self, cfg: NetworkConfig, num_envs: int, n_agents: int, n_targets: int, device: torch.device, dt_s: float
    ):
        self.cfg = cfg
        self.dt_s = float(dt_s)
        self.num_envs, self.n_agents, self.n_targets = num_envs, n_agents, n_targets
        self.device = torch.device(device)
        self.cluster = cluster_of_agents(n_agents, cfg).to(self.device)  # [N]
        self.n_clusters = int(self.cluster.max()) + 1
        self.cluster_onehot = torch.nn.functional.one_hot(self.cluster, self.n_clusters).float()  # [N, C]
        self.same_cluster = self.cluster.unsqueeze(0) == self.cluster.unsqueeze(1)  # [N, N]
        self.target_cluster = cluster_of_targets(n_targets, self.n_clusters).to(self.device)  # [M]

    @abc.abstractmethod
    def reset(self, env_ids: torch.Tensor, inp: NetworkInput) -> None:
        """Forget everything for environments `env_ids` (long [k]); `inp` is their first state."""

    @abc.abstractmethod
    def exchange(self, inp: NetworkInput) -> NetworkOutput:
        """Run one policy step of communication."""

    def head_view(self) -> HeadView | None:
        """What the heads know for their task allocation; None: they know every member's true state
        and track (the ideal network)."""
        return None

    def learns_decision_now(self, alive: torch.Tensor) -> torch.Tensor:
        """[B, N] bool: the AUVs that act on a new task decision of their head at once, without a
        beacon (alive [B, N]). The ideal network tells everyone instantly."""
        return alive

    @abc.abstractmethod
    def heads(self, alive: torch.Tensor) -> torch.Tensor:
        """[B, N] bool: the AUVs that are LC-AUVs now (alive [B, N])."""

    def reseed(self, seed: int) -> None:  # noqa: B027 (a default that does nothing, not an abstract method)
        """Seed the draws the network makes from a generator of its own (none here)."""

    def random_state(self) -> torch.Tensor | None:
        """The state of that generator, for a checkpoint (None: there is none)."""
        return None

    def set_random_state(self, state: torch.Tensor) -> None:
        raise ValueError(f"{type(self).__name__} has no generator of its own to restore")


class IdealNetwork(Network):
    """Every node hears every live node of the whole network instantly and without loss.

    Detections are shared inside each cluster (the cluster head relays them in `Loc_Request`);
    neighbour positions are shared network-wide (every node overhears every beacon).
    """

    def reset(self, env_ids: torch.Tensor, inp: NetworkInput) -> None:
        return None

    def exchange(self, inp: NetworkInput) -> NetworkOutput:
        B, N, _ = inp.pos_est.shape
        alive = inp.alive
        pair_alive = alive.unsqueeze(1) & alive.unsqueeze(2)  # [B, N, N]
        eye = torch.eye(N, dtype=torch.bool, device=alive.device)
        topology = pair_alive | eye
        info, vec, valid = self._cluster_shared_info(inp)
        task = inp.head_assignment.clamp(min=0).unsqueeze(-1)  # [B, N, 1]
        zeros_b = torch.zeros(B, device=alive.device)
        return NetworkOutput(
            neighbor_pos=inp.pos_est.unsqueeze(1).expand(B, N, N, 3),
            neighbor_vel=inp.vel_est.unsqueeze(1).expand(B, N, N, 3),
            neighbor_age_s=torch.zeros(B, 1, 1, device=alive.device).expand(B, N, N),
            neighbor_known=pair_alive & ~eye,
            target_info=info,
            target_info_vec=vec,
            target_info_valid=valid,
            assignment=inp.head_assignment,
            ring_slot=inp.head_ring_slot,
            ring_group=inp.head_ring_group,
            ring_phase=torch.gather(inp.head_ring_phase, 1, task.squeeze(-1)),
            task_pos=torch.gather(inp.head_est_pos, 1, task.expand(B, N, 3)),
            task_std=torch.gather(inp.head_est_std, 1, task.squeeze(-1)),
            topology=topology,
            reception=alive,
            bits_sent=torch.zeros(B, N, device=alive.device),
            roles=role_of_agents(self._first_alive_member(alive), N),
            replan=torch.zeros(B, dtype=torch.bool, device=alive.device),
            delivered=zeros_b,
            expected=zeros_b.clone(),
            naive_bits=naive_broadcast_bits(alive, inp.det_valid, self.cfg.schedule.cycle_s, self.dt_s),
        )

    def heads(self, alive: torch.Tensor) -> torch.Tensor:
        return role_of_agents(self._first_alive_member(alive), alive.shape[1]) == HEAD

    def _first_alive_member(self, alive: torch.Tensor) -> torch.Tensor:
        """Head of every cluster under the ideal network: its first live AUV, [B, C] (-1: none)."""
        B, N = alive.shape
        index = torch.arange(N, device=alive.device)
        score = torch.where(alive, index, N)  # [B, N]: a dead AUV scores past every live one
        first = torch.full((B, self.n_clusters), N, dtype=torch.long, device=alive.device)
        first.scatter_reduce_(1, self.cluster.expand(B, N), score, "amin")  # [B, C]
        return torch.where(first < N, first, -1)

    def _cluster_shared_info(self, inp: NetworkInput) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sum of the other cluster members' information on each AUV's assigned target.

        Information-form fusion (Bar-Shalom et al. 2001, §8.5): independent position measurements
        of one target add up as R^-1 and R^-1 z. Summing per (cluster, target) first keeps the
        cost O(B*N*M) instead of O(B*N*N): every detection added into the row of its world,
        cluster and target (`index_add_`), each receiver's row read back (`index_select`), minus
        its own detection.
        """
        B, N = inp.det_valid.shape
        M = self.n_targets
        CM = self.n_clusters * M
        w = (inp.det_valid & inp.alive).float()  # [B, N]
        payload = torch.cat([inp.det_info.flatten(2), inp.det_info_vec, torch.ones_like(w).unsqueeze(-1)], -1)
        payload = payload.mul_(w.unsqueeze(-1)).view(B * N, 13)  # R^-1, R^-1 z and a count, of the valid detections
        world = torch.arange(B, device=w.device).unsqueeze(-1) * CM
        sender = (world + self.cluster * M + inp.det_target).view(-1)  # [B * N] its (world, cluster, target) row
        sums = torch.zeros(B * CM, 13, device=w.device).index_add_(0, sender, payload)
        assign = inp.head_assignment.clamp(min=0)  # [B, N]
        receiver = (world + self.cluster * M + assign).view(-1)
        own = (inp.det_target == assign).float().view(B * N, 1)  # own detection is in that sum
        got = (sums.index_select(0, receiver) - own * payload).view(B, N, 13)
        info = got[..., :9].reshape(B, N, 3, 3)
        vec = got[..., 9:12]
        valid = got[..., 12] > 0.5
        return info, vec, valid & inp.alive


def make_network(
    cfg: NetworkConfig,
    num_envs: int,
    n_agents: int,
    n_targets: int,
    device: torch.device,
    *,
    arena_size_m: float,
    depth_m: float,
    dt_s: float,
    generator: torch.Generator,
) -> Network:
    """The network of `cfg.kind`. The acoustic one needs the arena (guard times, sound paths), the
    policy step (which slots fall in a step) and the generator its packets are drawn from."""
    if cfg.kind == "ideal":
        return IdealNetwork(cfg, num_envs, n_agents, n_targets, device, dt_s)
    if cfg.kind == "acoustic":
        from samarl.comms.acoustic import AcousticNetwork

        return AcousticNetwork(
            cfg,
            num_envs,
            n_agents,
            n_targets,
            device,
            arena_size_m=arena_size_m,
            depth_m=depth_m,
            dt_s=dt_s,
            generator=generator,
        )
    raise ValueError(f"network.kind={cfg.kind!r} is not available; allowed: 'ideal', 'acoustic'")
