"""The paper's beacon network over the acoustic channel (docs/communication.md), batched over [B, N].

Nodes: the N AUVs and the USV-GC (node N, at `network.usv_position_m`). Every cluster has its
own frequency band (FDMA: the modem band and bit rate split into C equal shares, all evaluated at
the modem's carrier), and inside its band a TDMA cycle of `network.schedule.cycle_s`:
Glo_Request (USV-GC -> LC-AUV), Loc_Request (LC-AUV -> followers, broadcast), one Loc_Reply per
follower (follower -> LC-AUV, overheard), Glo_Reply (LC-AUV -> USV-GC); `comms.schedule`
builds the slot table of each band. Receivers digitise the whole modem band, so every node
decodes every band (neighbour tables fill across clusters for free) except while it transmits
(half-duplex). With `schedule.mac = "aloha"` every packet of a cycle instead starts at a
uniform time, early enough to reach every node before the cycle ends.

One policy step (the mission clock runs over (t - dt, t]):

1. heads: a cluster whose followers have not heard a Loc_Request from their LC-AUV for
   `roles.silence_cycles` cycles elects a new one (`comms.roles`);
2. send: every slot whose start falls in the step and whose sender is alive transmits. For each
   packet and every receiver: range from the true positions, bits from the codec (`bit_length`),
   fate from `sample_delivery` (fading, the Gilbert-Elliott burst state of that directed link,
   obstacle shadowing via `Obstacles.path_blocked` behind a broad phase, half-duplex), and the packet is lost where
   another packet of its band overlaps it at the receiver (no capture; shadowed interferers do
   not count). The content is the sender's state of this step, quantised exactly as the codec
   would (`comms.quantize`);
3. receive: a packet is applied in the step in which its reception ends, at
   send time + airtime + range / c (so a packet whose reception ends after the step is applied
   in the next one); ages count from its header timestamp, the send time.

Content: Loc_Reply carries AUV_state, Instant_reward, Error_flag and the sender's detection of
its target (the receiver rebuilds the measurement covariance from the sonar model: the sender's
information matrix is used); every AUV that decodes it updates its neighbour table, fuses the
detection if it tracks that target, and keeps it as its latest fix of the target. Loc_Request
carries the head's own AUV_state, Local_task (target, ring slot, group size of every member) and
the fused estimate and ring phase of every member's target; every AUV that decodes it puts the
head in its neighbour table, and the members of its cluster act on the last one they received.
Glo_Request and Glo_Reply are scheduled, sent, drawn and counted; nothing in the environment acts
on their content (the mission split and the coarse fixes are fixed at launch), so it is not
assembled.

Everything a step does runs on tensors of the packets actually sent or arriving (indices from
`nonzero`), so the Python cost of a step does not depend on N, and the work grows with the
traffic. Interpretations the paper leaves open are listed in docs/communication.md.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from samarl.comms import quantize as qz
from samarl.comms.beacons import BeaconType, bit_length
from samarl.comms.channel import GilbertElliottState, sound_speed_m_s, step_two_state, two_state_rates
from samarl.comms.config import NetworkConfig
from samarl.comms.network import (
    HeadView,
    Network,
    NetworkInput,
    NetworkOutput,
    naive_broadcast_bits,
)
from samarl.comms.roles import HEAD, elect_heads, expected_delivery, follower_rank, link_quality_degree, role_of_agents
from samarl.comms.schedule import aloha_start_times
from samarl.comms.bands import arena_reach_m, band_schedules
from samarl.comms.packets import (
    GLO_REPLY,
    GLO_REQUEST,
    LINK_CLASSES,
    LOC_REPLY,
    LOC_REQUEST,
    REPLY_WIDTH,
    TALLY_COLUMNS,
    TASK_WIDTH,
    _CLASS_OF_TYPE,
    _T_EST,
    _T_GROUP,
    _T_PHASE,
    _T_SLOT,
    _T_TARGET,
)
from samarl.comms.reception import receive
from samarl.comms.transmission import packet_contents, target_estimates_carried, traffic_totals, transmit
from samarl.env.seeding import independent_seeds
from samarl.tensorstate import TensorState
from samarl.world.tensorops import as_float, gt, le
from samarl.world.tensorops import ge as geq


@dataclasses.dataclass
class AcousticState(TensorState):
    """Everything the network keeps between steps, batch axis first (S slots, R = N + 1 nodes)."""

    last_time_s: torch.Tensor  # [B] clock of the last step that advanced the network
    cycle_index: torch.Tensor  # [B] long, the beacon cycle the clock is in
    occ_start_s: torch.Tensor  # [B, S, 3] start of every slot within the previous, current and next cycle
    head: torch.Tensor  # [B, C] long, the LC-AUV of every cluster (-1: none left)
    known_head: torch.Tensor  # [B, N] long, the head each AUV last heard a Loc_Request from
    head_heard_s: torch.Tensor  # [B, N] timestamp of that Loc_Request
    presumed: torch.Tensor  # [B, N] bool, the head of i's cluster believes i alive
    own_pos: torch.Tensor  # [B, N, 3] each AUV's own position estimate at the last step
    nb_pos: torch.Tensor  # [B, N, N, 3] i's last received position of j (the launch plan until then)
    nb_vel: torch.Tensor  # [B, N, N, 3]
    nb_stamp_s: torch.Tensor  # [B, N, N] timestamp of that information
    nb_known: torch.Tensor  # [B, N, N] bool, i has received a Loc_Reply from j
    task_target: torch.Tensor  # [B, N] long, Local_task each AUV acts on
    task_slot: torch.Tensor  # [B, N] long
    task_group: torch.Tensor  # [B, N] long
    task_est: torch.Tensor  # [B, N, 8] fused estimate of that target: position, velocity, std, age
    task_phase: torch.Tensor  # [B, N] ring phase of that target [rad]
    fix_pos: torch.Tensor  # [B, N, M, 3] i's latest received fix of target m (fused detections of one step)
    fix_var: torch.Tensor  # [B, N, M] its variance per axis
    fix_stamp_s: torch.Tensor  # [B, N, M] its timestamp, -inf when none
    ge: GilbertElliottState  # bad [B, R, R], burst state of every directed link
    buf_delivered: torch.Tensor  # [B, S, R] bool, the slot's last packet reaches receiver r
    buf_complete_s: torch.Tensor  # [B, S, R] when its reception at r ends
    buf_send_s: torch.Tensor  # [B, S] its header timestamp
    buf_sender: torch.Tensor  # [B, S] long, its sender (N: the USV-GC)
    buf_reply: torch.Tensor  # [B, S, REPLY_WIDTH] its Loc_Reply content
    buf_task: torch.Tensor  # [B, C, P, TASK_WIDTH] the cluster's last Loc_Request content
    tally: torch.Tensor  # [B, L, TALLY] per link class: see TALLY_COLUMNS
    link_tries: torch.Tensor  # [B, R, R] receptions tried on each directed link (receiver alive)
    link_delivered: torch.Tensor  # [B, R, R] of those, delivered
    bits_total: torch.Tensor  # [B, R] bits sent by each node since the reset
    deaf: torch.Tensor | None = None  # [B, R] bool, the receiver is in a deaf spell (network.loss.burst; else None)


class AcousticNetwork(Network):
    """The beacon network over the acoustic channel. Build with `make_network` (network.kind = "acoustic")."""

    def __init__(
        self,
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
    ):
        super().__init__(cfg, num_envs, n_agents, n_targets, device, dt_s)
        dev = self.device
        self.dt, self.cycle = float(dt_s), float(cfg.schedule.cycle_s)
        self.generator = generator
        band, self.schedules = band_schedules(cfg, n_agents, n_targets, arena_size_m, depth_m, dt_s)
        self.channel = band.channel
        self.sound_speed = sound_speed_m_s(self.channel)
        self.reach_s = arena_reach_m(arena_size_m, depth_m) / self.sound_speed
        self.silence_s = cfg.roles.silence_cycles * self.cycle
        self.loss = cfg.loss
        # The extra loss draws from a generator of its own, so the worlds' other draws (currents,
        # targets, sonar, the channel itself) stay those of the same worlds without it: a condition
        # with loss is compared with the nominal one on paired worlds. Seeded by `reseed`.
        self.loss_generator = torch.Generator(device=generator.device) if cfg.loss.active else None
        # Deaf spells step once per policy step: a spell of L cycles lasts L * cycle / dt steps.
        self._deaf_rates = (
            two_state_rates(cfg.loss.burst, max(cfg.loss.burst_mean_cycles * self.cycle / self.dt, 1.0))
            if cfg.loss.burst > 0.0
            else None
        )
        N, C = n_agents, self.n_clusters
        self.R, self.usv = N + 1, N
        self.usv_pos = torch.tensor(cfg.usv_position_m, dtype=torch.float32, device=dev)  # [3]

        # Members of every cluster, in index order: members [C, P] (padded), place of each AUV.
        sizes = torch.bincount(self.cluster, minlength=C)
        self.P = int(sizes.max())
        self.cluster_size = sizes  # [C]
        self.member_index = torch.arange(N, device=dev) - torch.cumsum(sizes, 0)[self.cluster] + sizes[self.cluster]
        self.members = torch.zeros(C, self.P, dtype=torch.long, device=dev)
        self.members[self.cluster, self.member_index] = torch.arange(N, device=dev)
        self.node_cluster = torch.cat([self.cluster, torch.tensor([-1], device=dev)])  # [R], USV-GC: -1
        self._member_slot = self.cluster * self.P + self.member_index  # [N] row of each AUV in [C * P]

        self._build_slot_tables()
        self.class_of_kind = torch.tensor([_CLASS_OF_TYPE.get(code, 0) for code in range(5)], device=dev)
        self.reply_bits = (
            bit_length(BeaconType.LOC_REPLY, has_detection=0),
            bit_length(BeaconType.LOC_REPLY, has_detection=1),
        )
        self._build_lookups(num_envs)
        self.state = self._blank(num_envs)

    def _build_slot_tables(self) -> None:
        """The slot tables of the bands, padded to S_c slots each and flattened to S = C * S_c: each
        slot's beacon, follower rank, start, airtime and bits, its band's other slots (`partners`),
        the first slot of each beacon per band, and every node's own slots (`J` at most)."""
        C, dev = self.n_clusters, self.device
        S_c = max(len(s.slots) for s in self.schedules)
        self.S_c, self.S = S_c, C * S_c
        kind = torch.zeros(C, S_c, dtype=torch.long)
        rank = torch.full((C, S_c), -1, dtype=torch.long)
        start = torch.zeros(C, S_c)
        airtime = torch.zeros(C, S_c)
        bits = torch.zeros(C, S_c)
        for c, sched in enumerate(self.schedules):  # once, at construction
            for i, slot in enumerate(sched.slots):
                kind[c, i], start[c, i], airtime[c, i], bits[c, i] = (
                    int(slot.beacon),
                    slot.start_s,
                    slot.airtime_s,
                    slot.bits,
                )
                rank[c, i] = -1 if slot.follower is None else slot.follower
        self.slot_kind = kind.flatten().to(dev)  # [S] BeaconType code, 0 for padding
        self.slot_rank = rank.flatten().to(dev)  # [S] follower rank of a Loc_Reply slot
        self.slot_start = start.flatten().to(dev)  # [S] start within the cycle [s]
        self.slot_airtime = airtime.flatten().to(dev)  # [S] airtime of the slot's longest packet [s]
        self.slot_bits = bits.flatten().to(dev)  # [S]
        self.slot_cluster = torch.arange(C, device=dev).repeat_interleave(S_c)  # [S]
        self.slot_valid = self.slot_kind > 0
        index = torch.arange(S_c, device=dev)
        others = index.unsqueeze(0).expand(S_c, S_c)[~torch.eye(S_c, dtype=torch.bool, device=dev)].view(S_c, S_c - 1)
        self.partners = self.slot_cluster.unsqueeze(-1) * S_c + others.repeat(C, 1)  # [S, S_c - 1] same band
        first_of = lambda code: (kind == code).float().argmax(1).to(dev) + torch.arange(C, device=dev) * S_c  # noqa: E731
        self.glo_request_slot, self.loc_request_slot, self.glo_reply_slot = (
            first_of(GLO_REQUEST),
            first_of(LOC_REQUEST),
            first_of(GLO_REPLY),
        )  # [C] each
        reply_slot = torch.full((C, max(self.P - 1, 1)), -1, dtype=torch.long)
        for c, sched in enumerate(self.schedules):
            for i, slot in enumerate(sched.slots):
                if slot.beacon == BeaconType.LOC_REPLY:
                    reply_slot[c, slot.follower] = c * S_c + i
        self.reply_slot = reply_slot.to(dev)  # [C, P - 1]
        self.J = max(2, C)  # own slots per node per cycle: LC-AUV 2, follower 1, USV-GC one per band
        usv_own = torch.full((self.J,), -1, dtype=torch.long, device=dev)
        usv_own[:C] = self.glo_request_slot
        self.usv_own = usv_own

    def _build_lookups(self, num_envs: int) -> None:
        """Constant index tables of the hot paths."""
        N, M, C, dev = self.n_agents, self.n_targets, self.n_clusters, self.device
        self._role_cache: tuple[torch.Tensor, ...] | None = None  # see _role_tables
        self._eye_flat = torch.eye(N, dtype=torch.bool, device=dev).flatten()  # [N * N], topology base
        self._cluster_mask = self.cluster == torch.arange(C, device=dev).unsqueeze(-1)  # [C, N] AUV n in cluster c
        self._cluster_member = self._cluster_mask.float()  # [C, N] 0/1
        self._agent_index = torch.arange(N, device=dev)  # [N]
        self._envs = torch.arange(num_envs, device=dev).unsqueeze(-1)  # [B, 1]
        self._nb_row = self._envs * (N * N) + self._agent_index  # [B, N] row (world, node 0, AUV) of [B * N * N]
        self._fix_row = self._envs * (N * M) + torch.arange(M, device=dev)  # [B, M] (world, AUV 0, target)

    # ------------------------------------------------------------------ state
    def _loss_draws(self, *shape: int) -> torch.Tensor:
        """U(0, 1) draws of the extra loss's generator, on the network's device."""
        g = self.loss_generator
        return torch.rand(shape, generator=g, device=g.device).to(self.device)

    def reseed(self, seed: int) -> None:
        if self.loss_generator is not None:
            self.loss_generator.manual_seed(independent_seeds(seed, 1)[0])

    def random_state(self) -> torch.Tensor | None:
        return None if self.loss_generator is None else self.loss_generator.get_state()

    def set_random_state(self, state: torch.Tensor) -> None:
        if self.loss_generator is None:
            super().set_random_state(state)
        self.loss_generator.set_state(state)

    def _blank(self, k: int) -> AcousticState:
        N, M, C, S, R, dev = self.n_agents, self.n_targets, self.n_clusters, self.S, self.R, self.device
        f = lambda *shape: torch.zeros(*shape, device=dev)  # noqa: E731
        long = lambda *shape: torch.zeros(*shape, dtype=torch.long, device=dev)  # noqa: E731
        boolean = lambda *shape: torch.zeros(*shape, dtype=torch.bool, device=dev)  # noqa: E731
        return AcousticState(
            last_time_s=torch.full((k,), -math.inf, device=dev),
            cycle_index=long(k),
            occ_start_s=f(k, S, 3),
            head=long(k, C),
            known_head=long(k, N),
            head_heard_s=f(k, N),
            presumed=boolean(k, N),
            own_pos=f(k, N, 3),
            nb_pos=f(k, N, N, 3),
            nb_vel=f(k, N, N, 3),
            nb_stamp_s=f(k, N, N),
            nb_known=boolean(k, N, N),
            task_target=long(k, N),
            task_slot=long(k, N),
            task_group=long(k, N),
            task_est=f(k, N, 8),
            task_phase=f(k, N),
            fix_pos=f(k, N, M, 3),
            fix_var=f(k, N, M),
            fix_stamp_s=torch.full((k, N, M), -math.inf, device=dev),
            ge=GilbertElliottState(bad=boolean(k, R, R)),
            buf_delivered=boolean(k, S, R),
            buf_complete_s=f(k, S, R),
            buf_send_s=f(k, S),
            buf_sender=long(k, S),
            buf_reply=f(k, S, REPLY_WIDTH),
            buf_task=f(k, C, self.P, TASK_WIDTH),
            tally=f(k, len(LINK_CLASSES), len(TALLY_COLUMNS)),
            link_tries=f(k, R, R),
            link_delivered=f(k, R, R),
            bits_total=f(k, R),
            deaf=boolean(k, R) if self._deaf_rates is not None else None,
        )

    def _cycle_starts(self, k: int) -> torch.Tensor:
        """Slot starts of one new cycle, [k, S]: the TDMA table, or ALOHA's uniform draws.

        ALOHA draws each packet's start in [0, cycle - (airtime + longest delay + dt)], so that it
        has reached every node before the cycle ends and before its slot's next packet is sent.
        """
        if self.cfg.schedule.mac == "tdma":
            return self.slot_start.expand(k, self.S)
        span = (self.slot_airtime + self.reach_s + self.dt).expand(k, self.S)
        return aloha_start_times(span, self.cycle, self.generator)

    def reset(self, env_ids: torch.Tensor, inp: NetworkInput) -> None:
        k, N = len(env_ids), self.n_agents
        fresh = self._blank(k)
        t0 = inp.time_s[env_ids].float()
        pos = inp.pos_est[env_ids]
        fresh.cycle_index = torch.floor(t0 / self.cycle).long()
        fresh.occ_start_s = torch.stack([self._cycle_starts(k) for _ in range(3)], -1)
        # The launch plan: every member's launch position is known, heard by nobody yet.
        fresh.nb_pos = pos.unsqueeze(1).expand(k, N, N, 3).clone()
        fresh.nb_stamp_s = t0.view(k, 1, 1).expand(k, N, N).clone()
        fresh.own_pos = pos.clone()
        fresh.head_heard_s = t0.view(k, 1).expand(k, N).clone()
        fresh.presumed = torch.ones(k, N, dtype=torch.bool, device=self.device)
        fresh.task_target = inp.head_assignment[env_ids].clone()
        fresh.task_slot = inp.head_ring_slot[env_ids].clone()
        fresh.task_group = inp.head_ring_group[env_ids].clone()
        est = target_estimates_carried(inp)[env_ids]  # [k, M, 8]
        fresh.task_est = torch.gather(est, 1, fresh.task_target.unsqueeze(-1).expand(k, N, 8))
        fresh.task_phase = torch.gather(qz.quantize_ring_phase(inp.head_ring_phase[env_ids]), 1, fresh.task_target)
        fresh.ge = GilbertElliottState.stationary((k, self.R, self.R), self.channel, self.generator, self.device)
        if fresh.deaf is not None:  # from the chain's stationary law
            fresh.deaf = self._loss_draws(k, self.R) < self.loss.burst
        self.state.assign_(env_ids, fresh)
        everyone = torch.ones(k, self.n_clusters, dtype=torch.bool, device=self.device)
        self._elect(env_ids, everyone, inp, launch=True)
        self.state.known_head[env_ids] = self.state.head[env_ids][:, self.cluster]

    # ------------------------------------------------------------------ roles
    def _elect(self, env_ids: torch.Tensor, need: torch.Tensor, inp: NetworkInput, launch: bool = False) -> None:
        """Elect the LC-AUV of the clusters `need [k, C]` of `env_ids` (comms.roles); `launch`: the
        first election, on the launch plan, where every member is believed alive."""
        st, N, k = self.state, self.n_agents, len(env_ids)
        t = inp.time_s[env_ids].float() if launch else st.last_time_s[env_ids].clamp(min=0.0)
        pos = inp.pos_est[env_ids]  # [k, N, 3] each candidate's own position
        table = st.nb_pos[env_ids]  # [k, N, N, 3] where it believes the others are
        if launch:
            believed = torch.ones(k, N, N, dtype=torch.bool, device=self.device)
        else:
            believed = (t.view(k, 1, 1) - st.nb_stamp_s[env_ids]) < self.silence_s
        eye = torch.eye(N, dtype=torch.bool, device=self.device)
        counted = believed & self.same_cluster & ~eye
        if inp.obstacles is not None:
            a = pos.unsqueeze(2).expand(k, N, N, 3).reshape(k, N * N, 3)
            blocked = inp.obstacles.select(env_ids).path_blocked(a, table.reshape(k, N * N, 3)).view(k, N, N)
        else:
            blocked = None
        quality = expected_delivery((table - pos.unsqueeze(2)).norm(dim=-1), self.reply_bits[1], self.channel, blocked)
        degree = link_quality_degree(quality, counted, self.cfg.roles.election_threshold)
        old = st.head[env_ids]  # [k, C]
        candidate = inp.alive[env_ids]
        if not launch:  # the silent head stands down
            candidate = candidate & ~(
                (old[:, self.cluster] == torch.arange(N, device=self.device)) & need[:, self.cluster]
            )
        new = elect_heads(degree, candidate, self.cluster, self.n_clusters)
        st.head[env_ids] = torch.where(need, new, old)
        # The new head gets silence_cycles cycles before its own silence counts.
        restart = need[:, self.cluster]  # [k, N]
        st.head_heard_s[env_ids] = torch.where(restart, t.view(k, 1), st.head_heard_s[env_ids])

    def _check_heads(self, inp: NetworkInput, t: torch.Tensor, advance: torch.Tensor) -> torch.Tensor:
        """Re-elect where the LC-AUV has been silent too long or is gone. Returns elected [B] bool."""
        st = self.state
        head_of = st.head.index_select(1, self.cluster)  # [B, N]
        follower = inp.alive & (head_of != self._agent_index)  # [B, N]
        heard = torch.where(follower, st.head_heard_s, -math.inf)
        # Per cluster [B, C] (cluster-major, so the reductions run over the AUVs): the latest Loc_Request
        # a follower heard, and whether it has followers / members (counts of 0/1, exact).
        last = torch.where(self._cluster_mask, heard.unsqueeze(1), -math.inf).amax(-1)
        has_follower = (as_float(follower) @ self.cluster_onehot) > 0
        has_member = (as_float(inp.alive) @ self.cluster_onehot) > 0
        silent = (t.unsqueeze(-1) - last > self.silence_s) & has_follower
        need = advance.unsqueeze(-1) & (silent | ((st.head < 0) & has_member))
        elected = need.any(-1)
        if bool(elected.any()):  # an event (a head died or drifted away), never a per-step cost
            ids = torch.nonzero(elected).squeeze(-1)
            self._elect(ids, need[ids], inp)
        return elected

    def _presumed_alive(self, t: torch.Tensor) -> torch.Tensor:
        """[B, N] bool: the head of i's cluster heard i within silence_cycles cycles (or is i)."""
        head_of, row = self._head_rows()
        return self._presumed(t, head_of, self.state.nb_stamp_s.view(-1).index_select(0, row).view_as(head_of))

    def _head_rows(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The head of every AUV's cluster [B, N] (-1: none) and the rows (world, head, AUV) of the
        [B * N * N] neighbour tables, flat [B * N] (head 0 where none)."""
        head_of = self.state.head.index_select(1, self.cluster)
        return head_of, (self._nb_row + head_of.clamp(min=0) * self.n_agents).view(-1)

    def _presumed(self, t: torch.Tensor, head_of: torch.Tensor, stamp: torch.Tensor) -> torch.Tensor:
        return ((t.unsqueeze(-1) - stamp < self.silence_s) | (head_of == self._agent_index)) & (head_of >= 0)

    def heads(self, alive: torch.Tensor) -> torch.Tensor:
        return (role_of_agents(self.state.head, self.n_agents) == HEAD) & alive

    def learns_decision_now(self, alive: torch.Tensor) -> torch.Tensor:
        """Only the LC-AUVs know their own decision before a Loc_Request carries it."""
        return (role_of_agents(self.state.head, self.n_agents) == HEAD) & alive

    def head_view(self) -> HeadView:
        st, B, N, M = self.state, self.num_envs, self.n_agents, self.n_targets
        t = st.last_time_s.clamp(min=0.0)
        head_of, row = self._head_rows()  # [B, N], the head's entry on each member
        is_head = head_of == self._agent_index
        pos = st.nb_pos.view(-1, 3).index_select(0, row).view(B, N, 3)
        stamp = st.nb_stamp_s.view(-1).index_select(0, row).view(B, N)
        age = t.unsqueeze(-1) - stamp
        head_of_target = st.head.index_select(1, self.target_cluster)  # [B, M]
        fix = (self._fix_row + head_of_target.clamp(min=0) * M).view(-1)  # (world, head, target) in [B * N * M]
        return HeadView(
            member_pos=torch.where(is_head.unsqueeze(-1), st.own_pos, pos),
            member_age_s=torch.where(is_head, torch.zeros_like(age), age),
            member_alive=self._presumed(t, head_of, stamp),
            head_of_target=head_of_target,
            fix_pos=st.fix_pos.view(-1, 3).index_select(0, fix).view(B, M, 3),
            fix_var=st.fix_var.view(-1).index_select(0, fix).view(B, M),
            fix_age_s=t.unsqueeze(-1) - st.fix_stamp_s.view(-1).index_select(0, fix).view(B, M),
        )

    # ------------------------------------------------------------------ one step
    def exchange(self, inp: NetworkInput) -> NetworkOutput:
        st, B, N = self.state, self.num_envs, self.n_agents
        dev = self.device
        t = inp.time_s.float()
        advance = t > st.last_time_s  # [B]; a second call at the same time only reads
        st.last_time_s = torch.where(advance, t, st.last_time_s)
        st.own_pos = torch.where(advance.view(B, 1, 1), inp.pos_est, st.own_pos)
        if st.deaf is not None:
            st.deaf = torch.where(
                advance.unsqueeze(-1), step_two_state(st.deaf, *self._deaf_rates, self.loss_generator), st.deaf
            )
        elected = self._check_heads(inp, t, advance)
        occ = self._roll_cycles(t, advance)

        alive_all = torch.cat([inp.alive, torch.ones(B, 1, dtype=torch.bool, device=dev)], 1)  # [B, R]
        sender, active = self._senders(alive_all)  # [B, S]
        in_step = (
            gt(occ, (t - self.dt).view(B, 1, 1)).mul_(le(occ, t.view(B, 1, 1))).mul_(geq(occ, 0.0))
        )  # [B, S, 3] 0/1
        send_s = (occ * in_step).sum(-1)  # [B, S]
        fired = (in_step.sum(-1) > 0) & active & advance.unsqueeze(-1)

        pos_all = torch.cat([inp.true_pos, self.usv_pos.expand(B, 1, 3)], 1)  # [B, R, 3]
        reply, task = packet_contents(self, inp)
        self._heads_know_their_plan(task, advance)
        bits_step, delivered_now, expected_now = transmit(
            self, inp, fired, send_s, occ, sender, active, pos_all, alive_all, reply, task
        )
        topology, reception, info, vec, valid = self._receive(t, advance)

        presumed = self._presumed_alive(t)
        replan = elected | (advance & (presumed != st.presumed).any(-1))
        st.presumed = torch.where(advance.unsqueeze(-1), presumed, st.presumed)
        roles = role_of_agents(st.head, N)
        return NetworkOutput(
            neighbor_pos=st.nb_pos,
            neighbor_vel=st.nb_vel,
            neighbor_age_s=t.view(B, 1, 1) - st.nb_stamp_s,
            neighbor_known=st.nb_known.clone(),
            target_info=info,
            target_info_vec=vec,
            target_info_valid=valid & inp.alive,
            assignment=st.task_target.clone(),
            ring_slot=st.task_slot.clone(),
            ring_group=st.task_group.clone(),
            ring_phase=st.task_phase.clone(),
            task_pos=st.task_est[..., 0:3].clone(),
            task_std=st.task_est[..., 6].clone(),
            topology=topology,
            reception=reception | ((roles == HEAD) & inp.alive),
            bits_sent=bits_step[:, :N],
            roles=roles,
            replan=replan,
            delivered=delivered_now,
            expected=expected_now,
            naive_bits=naive_broadcast_bits(inp.alive, inp.det_valid, self.cycle, self.dt) * advance,
        )

    def _roll_cycles(self, t: torch.Tensor, advance: torch.Tensor) -> torch.Tensor:
        """Roll the slot starts when a new cycle begins (ALOHA draws the next cycle's); returns every
        slot's absolute start in the previous, this and the next cycle, [B, S, 3]."""
        st, B = self.state, self.num_envs
        k_now = torch.floor(t / self.cycle).long()
        roll = advance & (k_now > st.cycle_index)
        rolled = torch.cat([st.occ_start_s[..., 1:], self._cycle_starts(B).unsqueeze(-1)], -1)
        st.occ_start_s = torch.where(roll.view(B, 1, 1), rolled, st.occ_start_s)
        st.cycle_index = torch.where(roll, k_now, st.cycle_index)
        shift = torch.arange(-1, 2, device=self.device).view(1, 1, 3)
        return (st.cycle_index.view(B, 1, 1) + shift).float() * self.cycle + st.occ_start_s

    def _heads_know_their_plan(self, task: torch.Tensor, advance: torch.Tensor) -> None:
        """An LC-AUV knows its own current decision without a beacon: its Local_task is its row of
        the plan (task [B, C, P, TASK_WIDTH])."""
        st = self.state
        own = (role_of_agents(st.head, self.n_agents) == HEAD) & advance.unsqueeze(-1)  # [B, N]
        mine = task.flatten(1, 2).index_select(1, self._member_slot)  # [B, N, TASK_WIDTH]
        st.task_target = torch.where(own, mine[..., _T_TARGET].long(), st.task_target)
        st.task_slot = torch.where(own, mine[..., _T_SLOT].long(), st.task_slot)
        st.task_group = torch.where(own, mine[..., _T_GROUP].long(), st.task_group)
        st.task_est = torch.where(own.unsqueeze(-1), mine[..., _T_EST], st.task_est)
        st.task_phase = torch.where(own, mine[..., _T_PHASE], st.task_phase)

    def _role_tables(self) -> tuple[torch.Tensor, ...]:
        """The tables that follow from the heads alone, which change only at an election: the
        senders (`_build_senders`) and every node's own slots (`_build_own_slots`). Kept until
        `state.head` differs from the heads they were built for."""
        head, cached = self.state.head, self._role_cache
        if cached is None or not torch.equal(cached[0], head):
            cached = self._role_cache = (head.clone(), *self._build_senders(), self._build_own_slots())
        return cached[1:]

    def _senders(self, alive_all: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Sender node of every slot under the current roles, [B, S] long, and whether it sends
        (alive_all [B, R]: the AUVs alive and the USV-GC); only the senders' being alive is read
        every step (`_role_tables`)."""
        sender, ok, node, _ = self._role_tables()
        return sender, ok & alive_all.view(-1).index_select(0, node).view_as(ok)

    def _build_senders(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        head = self.state.head[:, self.slot_cluster]  # [B, S]
        head_place = self.member_index[head.clamp(min=0)]
        place = self.slot_rank + (self.slot_rank >= head_place).long()  # followers skip the head's place
        size = self.cluster_size[self.slot_cluster]
        follower = self.members[self.slot_cluster, place.clamp(0, self.P - 1)]  # [B, S]
        kind = self.slot_kind
        sender = torch.where(
            kind == GLO_REQUEST, torch.full_like(head, self.usv), torch.where(kind == LOC_REPLY, follower, head)
        )
        ok = self.slot_valid & torch.where(kind == LOC_REPLY, place < size, head >= 0)
        sender = sender.clamp(min=0)
        node = (self._envs * self.R + sender).view(-1)  # (world, sender) in [B * R]
        return sender, ok, node

    def _own_slots(self) -> torch.Tensor:
        """The slots every node transmits in, [B, R, J] long (-1: none): an LC-AUV its Loc_Request
        and Glo_Reply, a follower its Loc_Reply, the USV-GC every band's Glo_Request (`_role_tables`)."""
        return self._role_tables()[3]

    def _build_own_slots(self) -> torch.Tensor:
        st, B, N = self.state, self.num_envs, self.n_agents
        head_of = st.head[:, self.cluster]  # [B, N]
        is_head = head_of == torch.arange(N, device=self.device)
        rank = follower_rank(st.head, self.cluster, self.member_index)  # [B, N]
        first = torch.where(
            is_head, self.loc_request_slot[self.cluster], self.reply_slot[self.cluster, rank.clamp(min=0)]
        )
        second = torch.where(is_head, self.glo_reply_slot[self.cluster], torch.full_like(first, -1))
        agents = torch.full((B, N, self.J), -1, dtype=torch.long, device=self.device)
        agents[..., 0], agents[..., 1] = first, second
        return torch.cat([agents, self.usv_own.expand(B, 1, self.J)], 1)

    def _receive(self, t: torch.Tensor, advance: torch.Tensor):
        """Apply the packets whose reception ends in this step (`samarl.comms.reception.receive`).
        Returns topology [B, N, N], reception [B, N] and the received information on every AUV's
        target ([B, N, 3, 3], [B, N, 3], [B, N])."""
        return receive(self, t, advance)

    # ------------------------------------------------------------------ accounting
    def traffic(self, env_ids: torch.Tensor | None = None) -> dict[str, dict[str, float]]:
        """Totals since the reset over the worlds `env_ids` (default all): `transmission.traffic_totals`."""
        return traffic_totals(self, env_ids)

    def link_delivery_ratio(self) -> torch.Tensor:
        """[B, R, R] delivered / tried on every directed link since the reset (nan where never tried)."""
        st = self.state
        return torch.where(
            st.link_tries > 0,
            st.link_delivered / st.link_tries.clamp(min=1.0),
            torch.full_like(st.link_tries, math.nan),
        )
