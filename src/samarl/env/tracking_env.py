"""The batched multi-AUV multi-target tracking environment: the engine.

B independent worlds step side by side as [B, N, ...] tensors. `TrackingEnv` simulates the ocean,
the vehicles, their sensors and the acoustic network; the task they are given (where episodes
start, the task allocation, the reward, the metrics, the observation and the global state) is a
`TrackingScenario` (samarl.env.scenario), whose hooks the engine calls. One policy step, in the
order of the paper's layers (docs/architecture.md):

    actions -> execution (setpoints, PID substeps, thrust and torque, dynamics with currents)
            -> collisions -> currents and targets move
            -> perception (ego-motion, active and passive sonar)
            -> network (what every AUV receives) -> tracking filter
            -> task allocation at the cluster heads (periodic, with hysteresis)
            -> reward, scene labels, metrics, observations, global state

No Python loop runs over agents or targets inside a step; the Python cost of a step does not
grow with N. The one loop over environments is the Hungarian task allocation, which runs only
at reset, on its period and after a fault.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from samarl.comms.network import NetworkInput, NetworkOutput, cluster_of_targets, make_network
from samarl.env.config import ScenarioConfig
from samarl.env.metrics import MetricTracker
from samarl.env.reward import COMPONENTS, Reward
from samarl.env.scenario import TrackingScenario
from samarl.env.scenes import N_SCENES
from samarl.env.spec import EnvSpec, StepResult, as_actions, batch_size, usable_device
from samarl.env.state import EnvState, from_flat
from samarl.env.tasking import head_view
from samarl.execution.flags import ErrorFlag, raise_flag
from samarl.execution.layer import ExecutionLayer
from samarl.execution.mapper import ACTION_DIM
from samarl.perception.ego import ego_estimate
from samarl.perception.sonar import active_sonar, passive_sonar, sonar_geometry
from samarl.perception.tracker import (
    from_information_form,
    information_form,
    kf_predict,
    kf_update_bearing,
    kf_update_position,
)
from samarl.world.collisions import CollisionInfo, detect_collisions, resolve_collisions
from samarl.world.targets import step_targets
from samarl.world.tensorops import as_float, channels_first, reshape_batch


class TrackingEnv:
    """Batched environment. Use `samarl.make_env` to build one from a preset; `scenario` replaces
    the tracking task's hooks (default: `TrackingScenario(cfg)`)."""

    def __init__(
        self,
        cfg: ScenarioConfig,
        num_envs: int = 1,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        autoreset: bool = False,
        scenario: TrackingScenario | None = None,
    ):
        self.cfg = cfg
        self.scenario = TrackingScenario(cfg) if scenario is None else scenario
        self.num_envs = batch_size(num_envs)
        self.device = usable_device(device)
        self.autoreset = autoreset
        self.n_agents = cfg.episode.n_auvs
        self.n_targets = cfg.episode.n_targets
        self.dt = cfg.episode.dt_s
        self.max_steps = cfg.episode.max_steps
        self.arena_size = cfg.world.arena.size_m
        self.v_max = cfg.world.auv.max_speed_m_s
        self.layout = self.scenario.layout
        self.generator = torch.Generator(device=self.device)
        seed = int(seed) if seed is not None else int(torch.randint(2**31, (1,)).item())
        self.generator.manual_seed(seed)
        self.network = make_network(
            cfg.network,
            num_envs,
            self.n_agents,
            self.n_targets,
            self.device,
            arena_size_m=self.arena_size,
            depth_m=cfg.world.arena.depth_max_m,
            dt_s=self.dt,
            generator=self.generator,
        )
        self.network.reseed(seed)
        self.cluster = self.network.cluster  # [N]
        self.n_clusters = self.network.n_clusters
        self.target_cluster = cluster_of_targets(self.n_targets, self.n_clusters).to(self.device)  # [M]
        self.execution = ExecutionLayer(cfg.execution, cfg.world.auv)
        self.n_obstacles = cfg.world.obstacles.count_max
        self.worlds: EnvState  # every per-world tensor, drawn by the first reset
        self.spec = EnvSpec(
            n_agents=self.n_agents,
            obs_dim=self.layout.size,
            state_dim=self.scenario.state_dim,
            act_dim=ACTION_DIM,
            n_scenes=N_SCENES,
            episode_limit=self.max_steps,
            extras=("reward_scene", "reward_general", "scene", "topology", "reception"),  # what _observe gives
        )
        self.metrics = MetricTracker(
            num_envs,
            self.n_agents,
            self.n_targets,
            COMPONENTS,
            cfg.reward.d_target_m,
            self.max_steps,
            self.dt,
            self.device,
            capacity_bps=cfg.network.channel.bit_rate_bps,
        )
        self._eye3 = torch.eye(3, device=self.device)
        self.apart = (1.0 - torch.eye(self.n_agents, device=self.device))[..., None]  # [N, N, 1]: i != j
        # Row b * N + i of a [B * N, ...] flattening: AUV i of world b.
        self.row_base = torch.arange(num_envs * self.n_agents, device=self.device).view(num_envs, self.n_agents)
        self._alloc_period_steps = max(1, round(cfg.network.allocation.period_s / self.dt))
        self._failed = torch.as_tensor(cfg.episode.failed_auvs, dtype=torch.long, device=self.device)  # [F]
        self._faults_scheduled = cfg.episode.has_faults
        self._initialised = False

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None) -> StepResult:
        if seed is not None:
            self.generator.manual_seed(int(seed))
            self.network.reseed(int(seed))
        all_envs = torch.arange(self.num_envs, device=self.device)
        self._begin_episodes(all_envs, first=not self._initialised)
        self._initialised = True
        return self._observe(torch.zeros(self.num_envs, self.n_agents, device=self.device), first=True)

    def _begin_episodes(self, env_ids: torch.Tensor, first: bool) -> None:
        """New worlds for `env_ids` (all of them on the first call): the scenario draws them and
        makes the launch plan; the metrics and the network start over."""
        fresh = self.scenario.sample_worlds(self, len(env_ids))
        if first:
            self.worlds = fresh
        else:
            self.worlds.assign_(env_ids, fresh)
        self.scenario.begin_episodes(self, env_ids)
        self.metrics.reset(env_ids)
        self.network.reset(env_ids, self._network_input(briefing=True))

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue the B episodes in progress exactly (for training resume)."""
        if not self._initialised:
            raise RuntimeError("call reset() before state_dict()")
        out: dict[str, Any] = {"generator": self.generator.get_state(), "worlds": self.worlds.as_dict()}
        out["metrics"] = self.metrics.state.as_dict()
        out["network"] = self.network.state.as_dict() if self.network.state is not None else None
        if self.network.random_state() is not None:
            out["network_generator"] = self.network.random_state()
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not self._initialised:
            self.reset()  # the layers' states are the templates the saved tensors are read into
        self.generator.set_state(state["generator"])
        if "network_generator" in state:
            self.network.set_random_state(state["network_generator"])
        # Copies, not views: the step updates some of these in place, and a state loaded twice
        # (rollouts from one saved state, samarl.diagnostics.action_gap) must give the same worlds.
        # (a checkpoint of an earlier version holds the worlds' fields at its top level)
        worlds = self.worlds.from_dict(state["worlds"]) if "worlds" in state else from_flat(self.worlds, state)
        self.worlds = worlds.to(self.device).clone()
        self.metrics.state = self.metrics.state.from_dict(state["metrics"]).to(self.device).clone()
        if state["network"] is not None:
            self.network.state = self.network.state.from_dict(state["network"]).to(self.device).clone()
        self._update_obstacle_view()
        self._initialised = True

    # ------------------------------------------------------------------ faults
    def fail_agents(self, env_ids: torch.Tensor | list[int], agent_ids: torch.Tensor | list[int]) -> None:
        """Switch AUVs off (a fault): they stop, stop sensing and transmitting, and leave the task."""
        env_ids = torch.as_tensor(env_ids, device=self.device, dtype=torch.long)
        agent_ids = torch.as_tensor(agent_ids, device=self.device, dtype=torch.long)
        failing = torch.zeros(len(env_ids), self.n_agents, dtype=torch.bool, device=self.device)
        failing[:, agent_ids] = True
        self._switch_off(env_ids, failing)

    def _switch_off(self, env_ids: torch.Tensor, failing: torch.Tensor) -> None:
        """AUVs `failing [k, N]` of the worlds `env_ids [k]` stop; the heads of the worlds where one
        did re-plan the task (a world spared, `fault_share`, keeps its plan)."""
        hit = (failing & self.worlds.alive[env_ids]).any(-1)
        self.worlds.alive[env_ids] &= ~failing
        self.scenario.allocate(self, torch.unique(env_ids[hit]))

    def _scheduled_faults(self, env_ids: torch.Tensor) -> torch.Tensor:
        """[k, N] bool, the AUVs of worlds `env_ids` that the episode's faults switch off now: the
        fixed `failed_auvs`, the `failed_heads` LC-AUVs of lowest index, and `failed_followers`
        followers drawn at random (the draws only when some are asked for), in the share
        `fault_share` of the worlds."""
        ep, k, N = self.cfg.episode, len(env_ids), self.n_agents
        alive = self.worlds.alive[env_ids]
        failing = torch.zeros(k, N, dtype=torch.bool, device=self.device)
        failing[:, self._failed] = True
        heads = self.network.heads(self.worlds.alive)[env_ids] & alive
        if ep.failed_heads:
            # Rank the live heads by index (others past them); the first failed_heads of each world fail.
            index = torch.arange(N, device=self.device).expand(k, N)
            order = torch.where(heads, index, index + N).argsort(dim=1)[:, : ep.failed_heads]
            failing |= torch.zeros_like(failing).scatter_(1, order, torch.gather(heads, 1, order))
        if ep.failed_followers:
            followers = alive & ~heads & ~failing
            score = torch.rand((k, N), generator=self.generator, device=self.generator.device).to(self.device)
            chosen = (
                torch.where(followers, score, torch.full_like(score, -1.0)).topk(ep.failed_followers, dim=1).indices
            )
            failing |= torch.zeros_like(failing).scatter_(1, chosen, torch.gather(followers, 1, chosen))
        if ep.fault_share < 1.0:  # the worlds whose episode has the fault (no draw at the default 1)
            struck = torch.rand(k, generator=self.generator, device=self.generator.device).to(self.device)
            failing &= (struck < ep.fault_share).unsqueeze(-1)
        return failing

    # ------------------------------------------------------------------ step
    def step(self, actions: torch.Tensor) -> StepResult:
        """One control cycle of every world: the paper's pipeline, layer by layer."""
        if not self._initialised:
            raise RuntimeError("call reset() before step()")
        actions = self._admit(as_actions(actions, self.num_envs, self.spec, self.device))
        approach_before = self.scenario.approach_distance(self)  # the shaping's Phi(s), the assignment in force
        flags, collisions = self._execute(actions)
        net = self._sense_and_communicate()
        self._replan(net)
        geometry = self.scenario.geometry(self)
        reward = self.scenario.reward(self, geometry, approach_before, collisions)
        self._remember(actions, reward)
        clearance = self._clearance()
        flags = self._raise_flags(flags, collisions, clearance)
        self.scenario.record_metrics(self, geometry, reward, collisions, net)
        terminated, truncated = self.scenario.episode_ends(self, collisions)
        info = self._info(collisions, flags, geometry.dist, reward, net, clearance)
        result = self._observe(
            reward.total,
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            net=net,
            clearance=clearance,
            dist=geometry.dist,
            info=info,
        )
        return self._end_episodes(result, terminated | truncated)

    def _admit(self, actions: torch.Tensor) -> torch.Tensor:
        """The faults due at this step, then the actions clamped to [-1, 1], zero for the lost AUVs."""
        if self._faults_scheduled:
            due = torch.nonzero(self.worlds.step_count == self.cfg.episode.fail_at_step).squeeze(-1)
            if len(due):
                self._switch_off(due, self._scheduled_faults(due))
        return actions.clamp(-1.0, 1.0) * self.worlds.alive.unsqueeze(-1)

    def _execute(self, actions: torch.Tensor) -> tuple[torch.Tensor, CollisionInfo]:
        """The execution layer (setpoints -> PID -> thrust/torque -> dynamics with the current,
        docs/environment.md: Execution), the collisions it leads to, then the currents and the
        targets move. Returns the autopilot's flags [B, N] and the collisions."""
        cfg, worlds = self.cfg, self.worlds
        executed = self.execution.step(
            worlds.auv,
            worlds.pid,
            actions,
            worlds.current.velocity_field(),
            worlds.ego.current if cfg.execution.current_compensation else None,
            self.dt,
        )
        worlds.auv, worlds.pid = executed.state, executed.pid
        # The obstacle distances and the seafloor under the AUVs serve the collision check and, where
        # no collision moved an AUV, the clearance and the obstacle observation of this step.
        sdf, floor = worlds.obstacles.signed_distance(worlds.auv.pos), worlds.terrain.floor_z(worlds.auv.pos)
        collisions = detect_collisions(
            worlds.auv.pos,
            cfg.world.auv.collision_radius_m,
            worlds.obstacles,
            worlds.terrain,
            self.arena_size,
            worlds.alive,
            obstacle_sdf=sdf,
            floor_z=floor,
        )
        worlds.auv = resolve_collisions(worlds.auv, collisions, worlds.obstacles, worlds.terrain, self.arena_size)
        moved = torch.nonzero(collisions.any.any(dim=-1)).squeeze(-1)
        if 2 * len(moved) > self.num_envs:
            # Most worlds: recompute them all, without the gathers and scatters (a world that did not
            # move gets the same values again).
            sdf, floor = worlds.obstacles.signed_distance(worlds.auv.pos), worlds.terrain.floor_z(worlds.auv.pos)
        elif len(moved):
            sdf[moved] = worlds.obstacles.select(moved).signed_distance(worlds.auv.pos[moved])
            floor[moved] = worlds.terrain.floor_z(worlds.auv.pos[moved], moved)
        worlds.current = worlds.current.step(self.dt, self.generator)
        worlds.targets = step_targets(
            worlds.targets,
            worlds.auv.pos,
            worlds.obstacles,
            worlds.terrain,
            self.arena_size,
            self.dt,
            cfg.world.targets,
            self.generator,
            auv_alive=worlds.alive,
        )
        worlds.step_count += 1
        self._update_obstacle_view(sdf, floor)
        return executed.flags, collisions

    def _replan(self, net: NetworkOutput) -> None:
        """The heads re-plan on their period, and when a head changed or lost sight of a member."""
        replan = (self.worlds.step_count % self._alloc_period_steps == 0) | net.replan
        if bool(replan.any()):
            self.scenario.allocate(self, torch.nonzero(replan).squeeze(-1))

    def _remember(self, actions: torch.Tensor, reward: Reward) -> None:
        """What the next step reads of this one: the velocity (smoothness), the action
        (observation) and the reward (the next Loc_Reply's Instant_reward)."""
        self.worlds.prev_vel = self.worlds.auv.vel_ground.clone()
        self.worlds.last_action = actions
        self.worlds.last_reward = reward.total

    def _raise_flags(self, flags: torch.Tensor, collisions: CollisionInfo, clearance: torch.Tensor) -> torch.Tensor:
        """The environment's error flags on top of the autopilot's saturation bits (the next
        Loc_Reply's Error_flag), [B, N] int32."""
        cfg = self.cfg
        flags = raise_flag(flags, ErrorFlag.TARGET_LOST, self.worlds.track.age_s > cfg.perception.tracker.fresh_age_s)
        flags = raise_flag(flags, ErrorFlag.COLLISION_RISK, clearance < cfg.execution.collision_risk_m)
        flags = raise_flag(flags, ErrorFlag.COLLIDED, collisions.any)
        flags = raise_flag(flags, ErrorFlag.FAULT, ~self.worlds.alive)
        self.worlds.last_flags = flags
        return flags

    def _info(
        self,
        collisions: CollisionInfo,
        flags: torch.Tensor,
        dist: torch.Tensor,
        reward: Reward,
        net: NetworkOutput,
        clearance: torch.Tensor,
    ) -> dict[str, Any]:
        """The step's `StepResult.info` (docs/environment.md lists its keys)."""
        return {
            "collisions": {
                "auv": collisions.auv,
                "obstacle": collisions.obstacle,
                "seafloor": collisions.seafloor,
                "wall": collisions.wall,
                "any": collisions.any,
            },
            "error_flags": flags,
            "dist_to_target": dist,
            "assignment": self.worlds.assignment.clone(),
            "roles": net.roles,
            "alive": self.worlds.alive.clone(),
            "reward_components": reward.components,
            "scene_label_inputs": {"clearance_m": clearance, "estimate_age_s": self.worlds.track.age_s.clone()},
        }

    def _end_episodes(self, result: StepResult, done: torch.Tensor) -> StepResult:
        """The ended episodes' statistics into `info["episode"]`; with auto-reset, their worlds
        start over and `result` carries the new first observation (the last one in `final_*`)."""
        if not done.any():
            return result
        ids = torch.nonzero(done).squeeze(-1)
        result.info["episode"] = {k: v for k, v in self.metrics.summarize(ids).items()}
        result.info["episode_env_ids"] = ids
        if self.autoreset:
            result.final_obs = result.obs.clone()
            result.final_state = result.state.clone()
            self._begin_episodes(ids, first=False)
            fresh = self._observe(torch.zeros_like(result.reward), first=True)
            result.obs[ids] = fresh.obs[ids]
            result.state[ids] = fresh.state[ids]
            for name in ("topology", "reception"):
                result.extras[name][ids] = fresh.extras[name][ids]
        return result

    # ------------------------------------------------------------------ perception + network
    def _network_input(self, briefing: bool = False, **measured: torch.Tensor) -> NetworkInput:
        """What the nodes transmit this step; without `measured` (det_info, det_info_vec,
        det_valid, det_rel_pos) nothing was detected (reset). `briefing`: the heads' estimates
        are the launch plan's (see `samarl.env.tasking.target_estimates`)."""
        B, N = self.num_envs, self.n_agents
        est_pos, est_vel, est_var, est_age = self.scenario.target_estimates(self, head_view(self, briefing))
        shapes = {"det_info": (B, N, 3, 3), "det_info_vec": (B, N, 3), "det_valid": (B, N), "det_rel_pos": (B, N, 3)}
        nothing = {
            name: torch.zeros(shape, dtype=torch.bool if name == "det_valid" else None, device=self.device)
            for name, shape in shapes.items()
            if name not in measured
        }
        return NetworkInput(
            time_s=self.worlds.step_count.float() * self.dt,
            pos_est=self.worlds.ego.pos,
            vel_est=self.worlds.ego.vel_ground,
            true_pos=self.worlds.auv.pos,
            alive=self.worlds.alive,
            det_target=self.worlds.assignment,
            head_assignment=self.worlds.task_target,
            head_ring_slot=self.worlds.task_slot,
            head_ring_group=self.worlds.task_group,
            head_ring_phase=self.worlds.task_phase,
            head_est_pos=est_pos,
            head_est_vel=est_vel,
            head_est_std=est_var.clamp(min=0).div(3).sqrt(),
            head_est_age_s=est_age,
            instant_reward=self.worlds.last_reward,
            error_flags=self.worlds.last_flags,
            obstacles=self.worlds.obstacles,
            **{**nothing, **measured},
        )

    def _sense_and_communicate(self) -> NetworkOutput:
        """Ego-motion, sonar pings, the network exchange, and the Kalman update of every AUV's track.

        Each AUV pings its assigned target (the one its tracker follows and its `Loc_Reply`
        reports), so sonar, shadowing and fusion cost O(B*N), not O(B*N*M).
        """
        cfg, B, N = self.cfg, self.num_envs, self.n_agents
        auv = self.worlds.auv
        self.worlds.ego = ego_estimate(auv.pos, auv.vel_ground, auv.vel_water, cfg.perception.ego, self.generator)
        assign = self.worlds.assignment
        tgt = torch.gather(self.worlds.targets.pos, 1, assign.unsqueeze(-1).expand(B, N, 3))  # [B, N, 3]
        blocked = self.worlds.obstacles.path_blocked(self.worlds.auv.pos, tgt)  # [B, N] sonar shadowing
        # The sonar functions take [B, N] observers x [B, M] targets; pair them as B*N worlds of 1 x 1.
        flat = (B * N, 1)
        observer, target = self.worlds.auv.pos.reshape(*flat, 3), tgt.view(*flat, 3)
        geometry = sonar_geometry(observer, target)
        alive, shadow = self.worlds.alive.view(*flat), blocked.view(*flat, 1)
        det = active_sonar(
            observer, target, cfg.perception.active, self.generator, alive=alive, blocked=shadow, geometry=geometry
        )
        detected = det.detected.view(B, N)
        # World-frame measurement: own position estimate + measured relative position.
        rel_pos = reshape_batch(det.rel_pos, B, N).contiguous()
        R = reshape_batch(det.rel_cov, B, N, k=2) + cfg.perception.ego.position_std_m**2 * self._eye3
        info, info_vec = information_form(self.worlds.ego.pos + rel_pos, R)
        inp = self._network_input(det_info=info, det_info_vec=info_vec, det_valid=detected, det_rel_pos=rel_pos)
        net = self.network.exchange(inp)
        # Act on the Local_task received; a new target restarts the track from the head's estimate.
        self.scenario.act_on(
            self,
            self.worlds.alive,
            net.assignment,
            net.ring_slot,
            net.ring_group,
            net.ring_phase,
            net.task_pos,
            net.task_std,
            restart=True,
        )
        own_valid = detected & (self.worlds.assignment == assign)  # own ping is about the task acted on
        own = own_valid.view(torch.uint8).to(info.dtype)
        valid = own_valid | net.target_info_valid
        z_comb, R_comb = from_information_form(
            torch.addcmul(net.target_info, info, own.view(B, N, 1, 1)),
            torch.addcmul(net.target_info_vec, info_vec, own.view(B, N, 1)),
            valid,
        )
        self.worlds.track = kf_predict(self.worlds.track, self.dt, cfg.perception.tracker)
        self.worlds.track = kf_update_position(self.worlds.track, z_comb, R_comb, valid)
        if cfg.perception.passive.enabled:
            pas = passive_sonar(
                observer, target, cfg.perception.passive, self.generator, alive=alive, blocked=shadow, geometry=geometry
            )
            pas_valid = pas.detected.view(B, N) & ~valid
            sigma = math.radians(cfg.perception.passive.sigma_bearing_deg)
            self.worlds.track = kf_update_bearing(
                self.worlds.track, self.worlds.ego.pos, pas.bearing.view(B, N), sigma, pas_valid
            )
        return net

    # ------------------------------------------------------------------ surroundings
    def _update_obstacle_view(self, sdf: torch.Tensor | None = None, floor: torch.Tensor | None = None) -> None:
        """Nearest obstacle of every AUV (`obstacle_near`: distance [B, N], unit direction [B, N, 3])
        and the seafloor z under it [B, N], once per step; `sdf`, `floor`: the AUVs' signed
        distances and seafloor, if known."""
        self.obstacle_near = self.worlds.obstacles.nearest(self.worlds.auv.pos, sdf)
        self._floor = self.worlds.terrain.floor_z(self.worlds.auv.pos) if floor is None else floor

    def _clearance(self) -> torch.Tensor:
        """Distance to the nearest obstacle, seafloor or wall, [B, N]."""
        obs_d, _ = self.obstacle_near
        x, y, z = channels_first(self.worlds.auv.pos, 1)
        altitude = z - self._floor
        half = self.arena_size / 2.0
        wall = torch.minimum((half - x.abs()).abs_(), (half - y.abs()).abs_())
        return torch.minimum(torch.minimum(obs_d, altitude), wall)

    def ring_points(self) -> torch.Tensor:
        """Each AUV's ring slot point around its target's estimate, [B, N, 3] (from Local_task)."""
        return self.scenario.ring_points(self)

    # ------------------------------------------------------------------ observation
    def _observe(
        self,
        reward_total: torch.Tensor,
        *,
        first: bool = False,
        reward: Reward | None = None,
        terminated: torch.Tensor | None = None,
        truncated: torch.Tensor | None = None,
        net: NetworkOutput | None = None,
        clearance: torch.Tensor | None = None,
        dist: torch.Tensor | None = None,
        info: dict[str, Any] | None = None,
    ) -> StepResult:
        """The StepResult of the worlds as they are: the scenario's observation, global state and
        scene labels; without `net` (a reset) the network exchanges once with nothing detected.
        `clearance`, `dist` (to the targets): this step's, where already computed."""
        B, N = self.num_envs, self.n_agents
        if first:
            self._update_obstacle_view()
        if net is None:
            net = self.network.exchange(self._network_input())
        if clearance is None:
            clearance = self._clearance()
        obs = self.scenario.observation(self, net)
        if not bool(self.worlds.alive.all()):  # a lost AUV observes zeros (times 1 would change nothing)
            obs.mul_(as_float(self.worlds.alive).unsqueeze(-1))
        state = self.scenario.global_state(self, net.topology)
        scene = self.scenario.scenes(self, clearance, dist)
        zeros_b = torch.zeros(B, dtype=torch.bool, device=self.device)
        zeros = torch.zeros(B, N, device=self.device)
        info = {} if info is None else info
        info.setdefault("roles", net.roles)
        return StepResult(
            obs=obs,
            state=state,
            reward=reward_total,
            terminated=terminated if terminated is not None else zeros_b,
            truncated=truncated if truncated is not None else zeros_b.clone(),
            extras={
                "reward_scene": reward.scene if reward is not None else zeros,
                "reward_general": reward.general if reward is not None else zeros.clone(),
                "scene": scene,
                "topology": net.topology,
                "reception": net.reception,
            },
            info=info,
        )
