"""MA-A3C: asynchronous advantage actor-critic with a centralised value, in worker processes.

Mnih, Badia, Mirza, Graves, Lillicrap, Harley, Silver, Kavukcuoglu. "Asynchronous Methods for Deep
Reinforcement Learning." ICML 2016 (arXiv 1602.01783), Algorithm S3.
Hogwild!: Recht, Re, Wright, Niu, NeurIPS 2011 (lock-free updates of shared parameters).

Each worker process owns an environment and a local copy of the networks. It repeats:

    theta' <- theta                                  (copy the shared parameters)
    run pi_theta' for n steps of its environment     (t_max = n_steps)
    R_t = r_t + gamma r_{t+1} + ... + gamma^{k} V(x_{t+k+1}),  the n-step return to the segment end
    d theta' = grad of the loss below on the segment
    apply d theta' to the shared theta with the shared optimiser, without locks (Hogwild)

so the shared model changes while workers are collecting with slightly older copies: that is A3C.

Choices made here (docs/baselines-onpolicy.md):
- **Multi-agent form**: the actor and the centralised value are MAPPO's networks (`mappo.py`):
  a shared Gaussian actor pi(u | o_i, e_i) with clipped actions and V(x_i) on the global state
  (agent-specific by default). All agents of a worker's environment are rows of one batch.
- **Shared optimiser**: Adam whose moment estimates live in shared memory (`SharedAdam`, as in
  the PyTorch A3C examples); the paper's best variant shared RMSProp's statistics the same way.
- **Returns**: the n-step return of the paper, computed as GAE with lambda = 1 (the two are equal),
  so a truncated episode bootstraps from its final state and a terminated one is cut, exactly as
  in MAPPO. No value normalisation (A3C has none).
- **Input and reward normalisation** (`normalize_observations`, `normalize_rewards`; off in the
  paper's form, on for the tracking task, as the on-policy core has them): running mean and
  variance of observations and states, and the variance of each (world, agent)'s discounted return
  to divide the reward by (`core/onpolicy.py`'s `ReturnScale`). The statistics live in shared
  memory (`SharedScaling`); each worker takes a snapshot of them with theta' at the start of a
  segment, acts and learns on the segment with that snapshot, and merges the segment's data into
  the shared statistics under a lock.
- **Processes**: `torch.multiprocessing` with the *forkserver* start method (*spawn* where there
  is none): workers start from a clean process, never by forking a parent that may run threads.
  The environment factory must therefore be picklable (e.g. a `functools.partial` of
  `samarl.make_env`), and a script that trains MA-A3C needs the `if __name__ == "__main__":`
  guard. Workers live as long as the algorithm (`close()` ends them).
- **How the trainer drives it** (`core.algorithm.SelfCollecting`): `collect(env, steps)` lets the
  workers run until the shared step counter has advanced by `steps` (the trainer asks for the
  steps up to its next evaluation or checkpoint), then all of them pause, so evaluation and
  checkpoints see a model no worker is writing. Workers reserve each segment's steps on the shared
  counter before collecting it, so a call overshoots by less than one segment. Their episodes
  continue across calls. Every transition a worker steps counts toward the trainer's budget.
  Without a factory of its own, each worker steps a copy of the trainer's environment (its
  num_envs worlds), reset with the worker's seed.
- **Seeds**: worker k seeds its environment and its action noise from (seed, k), but the order in
  which workers read and write the shared parameters depends on the operating system's
  scheduling, so two runs with the same seed differ: MA-A3C is not bit-reproducible.
- CPU only (shared memory tensors).
"""

from __future__ import annotations

import copy
import dataclasses
import os
import pickle
import queue
import time
import traceback
import weakref
from typing import Any, Callable, ClassVar

import torch
import torch.multiprocessing as mp
from pydantic import Field
from torch import nn

from samarl.algos.core.algorithm import Collected
from samarl.algos.core.base import AlgorithmBase
from samarl.algos.core.networks import MLP, Activation
from samarl.algos.core.normalization import RunningMeanStd
from samarl.algos.core.returns import gae
from samarl.algos.core.rollout import RolloutBuffer
from samarl.algos.core.seeding import derive_seed, make_generator, seeded_init
from samarl.algos.core.trainer import EpisodeTracker
from samarl.algos.mappo import GaussianActor, ValueInput, actor_input, value_input, value_input_dim
from samarl.configbase import StrictModel
from samarl.env.spec import BatchedMultiAgentEnv, EnvSpec, StepResult
from samarl.processes import exit_with_parent

EnvFactory = Callable[..., BatchedMultiAgentEnv]
"""A picklable callable: `env_factory(seed=s)` returns an auto-resetting batched environment."""

# ---------------------------------------------------------------------------- configuration


class MAA3CConfig(StrictModel):
    gamma: float = Field(0.99, gt=0.0, le=1.0, description="discount factor")
    n_steps: int = Field(5, ge=1, description="t_max: environment steps per worker per gradient")
    entropy_coef: float = Field(0.01, ge=0.0)
    value_loss_coef: float = Field(0.5, ge=0.0)
    lr: float = Field(3e-4, gt=0.0, description="shared Adam learning rate")
    adam_eps: float = Field(1e-5, gt=0.0)
    max_grad_norm: float | None = Field(10.0, gt=0.0, description="per-worker gradient-norm clip; None turns it off")
    hidden: tuple[int, ...] = Field((64, 64), min_length=1, description="MLP widths of actor and critic")
    activation: Activation = "relu"
    layer_norm: bool = False
    initial_action_std: float = Field(0.5, gt=0.0)
    value_input: ValueInput = "agent_specific"
    normalize_observations: bool = Field(
        False, description="running mean/std normalisation of actor and critic inputs, shared by the workers"
    )
    normalize_rewards: bool = Field(
        False, description="divide the reward by the std of its discounted return, shared by the workers"
    )
    num_workers: int = Field(0, ge=0, description="worker processes; 0 = one per CPU core")
    steps_per_update: int = Field(4000, ge=1, description="environment steps of one update() call")
    worker_timeout_s: float = Field(600.0, gt=0.0, description="longest wait for a worker's reply")


def worker_context() -> Any:
    """forkserver where the platform has it, else spawn. Both start workers from a clean
    single-threaded process (fork from a parent with threads can deadlock); forkserver's server
    imports this module and torch._dynamo (which building or unpickling an optimiser imports,
    about 4 s) once, so workers start in milliseconds instead of seconds."""
    if "forkserver" in mp.get_all_start_methods():
        context = mp.get_context("forkserver")
        context.set_forkserver_preload([__name__, "torch._dynamo"])
        return context
    return mp.get_context("spawn")


def default_worker_count() -> int:
    """One worker per core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


# ---------------------------------------------------------------------------- shared optimiser


class SharedAdam(torch.optim.Adam):
    """Adam with its state (step, first and second moments) allocated up front in shared memory,
    so every worker process updates the same statistics (the PyTorch A3C examples' SharedAdam;
    Mnih et al. 2016, §4 "shared RMSProp")."""

    def __init__(self, params, lr: float, eps: float) -> None:
        super().__init__(params, lr=lr, eps=eps)
        for group in self.param_groups:
            for p in group["params"]:
                state = self.state[p]
                state["step"] = torch.tensor(0.0)
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        self.share_memory()

    def share_memory(self) -> None:
        for state in self.state.values():
            for value in state.values():
                value.share_memory_()

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        super().load_state_dict(state_dict)  # replaces the state tensors with private copies
        self.share_memory()


# ---------------------------------------------------------------------------- shared normalisers


class SharedScaling(nn.Module):
    """The running statistics MA-A3C normalises with: observations, states and the discounted
    return G_t = gamma G_{t-1} (1 - done) + r_t of every (world, agent), pooled (the reward is
    divided by sqrt(Var[G] + 1e-8)). One instance in shared memory is what `act` reads and
    checkpoints hold; each worker keeps a private snapshot (`snapshot_from`) for its segment."""

    def __init__(self, obs_dim: int, state_dim: int, config: MAA3CConfig) -> None:
        super().__init__()
        self.normalize_observations, self.normalize_rewards = config.normalize_observations, config.normalize_rewards
        self.obs = RunningMeanStd(obs_dim)
        self.state = RunningMeanStd(state_dim)
        self.returns = RunningMeanStd(1)

    @property
    def active(self) -> bool:
        return self.normalize_observations or self.normalize_rewards

    @staticmethod
    def _normalize(stats: RunningMeanStd, x: torch.Tensor) -> torch.Tensor:
        """x normalised once the statistics hold data (the first segment of a run sees none)."""
        return stats.normalize(x) if stats.count > 0 else x

    def observations(self, obs: torch.Tensor) -> torch.Tensor:
        return self._normalize(self.obs, obs) if self.normalize_observations else obs

    @torch.no_grad()
    def snapshot_from(self, shared: SharedScaling, lock: Any) -> None:
        with lock:
            for mine, theirs in zip(self.buffers(), shared.buffers()):
                mine.copy_(theirs)

    @torch.no_grad()
    def merge(self, obs: torch.Tensor, state: torch.Tensor, running_return: torch.Tensor, lock: Any) -> None:
        """Add one step's obs [B, N, O], state [B, S] and running returns [B, N] to the statistics."""
        with lock:
            if self.normalize_observations:
                self.obs.update(obs)
                self.state.update(state)
            if self.normalize_rewards:
                self.returns.update(running_return.reshape(-1, 1))

    def segment(self, data: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The segment as the loss reads it: inputs normalised, rewards scaled (a new dict)."""
        data = dict(data)
        if self.normalize_observations:
            for key in ("obs", "next_obs"):
                data[key] = self._normalize(self.obs, data[key])
            for key in ("state", "next_state"):
                data[key] = self._normalize(self.state, data[key])
        if self.normalize_rewards and self.returns.count > 0:
            data["reward"] = data["reward"] / torch.sqrt(self.returns.var.to(data["reward"].dtype) + 1e-8)
        return data


# ---------------------------------------------------------------------------- the loss (paper order)


def n_step_returns(
    critic: MLP, rollout: dict[str, torch.Tensor], values: torch.Tensor, config: MAA3CConfig
) -> torch.Tensor:
    """R_t = sum_{k=0}^{t_max - t - 1} gamma^k r_{t+k} + gamma^{t_max - t} V(x_{t_max})   (Mnih et al. 2016,
    Algorithm S3), cut at terminations and bootstrapped from the final state at truncations.

    With lambda = 1 GAE telescopes to exactly this return (A_t + V(x_t) = R_t), so it is computed
    by the core's `gae`. values [T, B, N] are V(x_t) (detached); returns [T, B, N]."""
    with torch.no_grad():
        next_x = value_input(rollout["next_obs"], rollout["next_state"], config.value_input)
        next_values = critic.forward_agents(next_x).squeeze(-1)
        _, returns = gae(
            rollout["reward"], values, next_values, rollout["terminated"], rollout["truncated"], config.gamma, lam=1.0
        )
    return returns


def a3c_loss(
    actor: GaussianActor, critic: MLP, rollout: dict[str, torch.Tensor], config: MAA3CConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """The loss of one worker's segment, averaged over its T * B * N agent rows:

        policy:  -log pi(u_t | o_t) (R_t - V(x_t)) - beta H(pi(. | o_t))     (advantage fixed)
        value:   c_V (R_t - V(x_t))^2

    (Mnih et al. 2016, §4 and Algorithm S3; the entropy term is their eq. in §4, beta = entropy_coef.)"""
    x = value_input(rollout["obs"], rollout["state"], config.value_input)
    values = critic.forward_agents(x).squeeze(-1)  # [T, B, N]
    returns = n_step_returns(critic, rollout, values.detach(), config)
    advantage = (returns - values).detach()
    dist = actor.distribution(actor_input(rollout["obs"]))
    log_prob = dist.log_prob(rollout["raw_action"]).sum(-1)  # [T, B, N]
    entropy = dist.entropy().sum(-1).mean()
    policy_loss = -(log_prob * advantage).mean() - config.entropy_coef * entropy
    value_loss = ((returns - values) ** 2).mean()
    stats = {"policy_loss": policy_loss.item(), "value_loss": value_loss.item(), "entropy": entropy.item()}
    return policy_loss + config.value_loss_coef * value_loss, stats


# ---------------------------------------------------------------------------- worker processes


class EnvCopies:
    """The default factory: copies of one environment. It holds the environment as plain pickled
    bytes, so sending the factory to a worker neither moves the original's tensors into shared
    memory nor couples the copies to it."""

    def __init__(self, template: BatchedMultiAgentEnv) -> None:
        self.template = pickle.dumps(template)

    def __call__(self, seed: int) -> BatchedMultiAgentEnv:
        return pickle.loads(self.template)  # the worker resets it with `seed`


@dataclasses.dataclass
class WorkerSetup:
    rank: int
    spec: EnvSpec
    config: MAA3CConfig
    env_factory: EnvFactory
    env_seed: int
    noise_seed: int


def _reserve(counter: Any, steps: int, target: int) -> bool:
    """Take `steps` of the shared budget if it is not yet spent (atomically)."""
    with counter.get_lock():
        if counter.value >= target:
            return False
        counter.value += steps
        return True


def worker_main(
    setup: WorkerSetup,
    actor: GaussianActor,
    critic: nn.Module,
    optimizer: SharedAdam,
    scaling: SharedScaling,
    scaling_lock: Any,
    env_steps: Any,
    commands: Any,
    replies: Any,
) -> None:
    """One A3C worker (a separate process). Waits for a target step count, runs segments until the
    shared counter reaches it, replies with its statistics, and waits again; `None` ends it, and so
    does the end of the parent process."""
    exit_with_parent()
    torch.set_num_threads(1)
    try:
        c = setup.config
        env = setup.env_factory(seed=setup.env_seed)
        result: StepResult = env.reset(seed=setup.env_seed)
        tracker = EpisodeTracker(env.num_envs, setup.spec.n_agents, torch.device("cpu"))
        generator = make_generator(setup.noise_seed)
        local_actor, local_critic, local_scaling = copy.deepcopy(actor), copy.deepcopy(critic), copy.deepcopy(scaling)
        running_return = torch.zeros(env.num_envs, setup.spec.n_agents)  # G of every (world, agent)
        shared_params = [*actor.parameters(), *critic.parameters()]
        local_params = [*local_actor.parameters(), *local_critic.parameters()]
        rollout = RolloutBuffer(c.n_steps)
        segment_steps = c.n_steps * env.num_envs
        while (target := commands.get()) is not None:
            started = time.time()
            sums: dict[str, float] = {}
            updates, steps, change = 0, 0, 0.0
            episodes: list[dict[str, Any]] = []
            while _reserve(env_steps, segment_steps, target):
                # theta' <- theta
                local_actor.load_state_dict(actor.state_dict())
                local_critic.load_state_dict(critic.state_dict())
                if scaling.active:
                    local_scaling.snapshot_from(scaling, scaling_lock)
                for _ in range(c.n_steps):
                    u, _ = local_actor.sample(actor_input(local_scaling.observations(result.obs)), generator)
                    actions = u.clamp(-1.0, 1.0)
                    after = env.step(actions)
                    rollout.add(result, actions, after, raw_action=u)
                    episodes.extend(tracker.step(after))
                    if scaling.active:
                        running_return.mul_(c.gamma).add_(after.reward)
                        scaling.merge(result.obs, result.state, running_return, scaling_lock)
                        running_return[after.done] = 0.0
                    result = after
                loss, stats = a3c_loss(local_actor, local_critic, local_scaling.segment(rollout.data()), c)
                rollout.clear()
                for p in local_params:
                    p.grad = None
                loss.backward()
                if c.max_grad_norm is not None:
                    stats["grad_norm"] = float(nn.utils.clip_grad_norm_(local_params, c.max_grad_norm))
                # d theta' applied to the shared theta, no lock (Hogwild)
                before = torch.cat([p.detach().flatten() for p in shared_params])
                for shared, local in zip(shared_params, local_params):
                    shared.grad = local.grad
                optimizer.step()
                change += float((torch.cat([p.detach().flatten() for p in shared_params]) - before).norm())
                for key, value in stats.items():
                    sums[key] = sums.get(key, 0.0) + value
                updates += 1
                steps += segment_steps
            replies.put(
                {
                    "rank": setup.rank,
                    "pid": os.getpid(),
                    "updates": updates,
                    "env_steps": steps,
                    "param_change": change,
                    "started": started,
                    "finished": time.time(),
                    "sums": sums,
                    "episodes": episodes,
                }
            )
    except BaseException:  # reported to the parent, which raises it
        replies.put({"rank": setup.rank, "error": traceback.format_exc()})


def _stop_workers(processes: list, commands: list) -> None:
    for q in commands:
        try:
            q.put(None)
        except (OSError, ValueError):
            pass
    for p in processes:
        p.join(timeout=10)
        if p.is_alive():
            p.terminate()
            p.join()


# ---------------------------------------------------------------------------- the algorithm


class MAA3C(AlgorithmBase):
    """MA-A3C. `act`, `state_dict` and `load_state_dict` work in this process on the shared model;
    training happens in the workers, started by the first `collect` / `update` call."""

    name: ClassVar[str] = "maa3c"
    config_class: ClassVar[type[MAA3CConfig]] = MAA3CConfig
    checkpointed = ("actor", "critic", "optimizer", "scaling")
    checkpoint_optional = ("scaling",)  # runs from before the normalisers existed had none
    config: MAA3CConfig

    def __init__(
        self,
        spec: EnvSpec,
        config: MAA3CConfig,
        *,
        device: torch.device | str = "cpu",
        seed: int = 0,
        env_factory: EnvFactory | None = None,
    ) -> None:
        if torch.device(device).type != "cpu":
            raise ValueError(f"MA-A3C shares its model between processes in CPU memory; device={device!r} is not cpu")
        super().__init__(spec, config, device=device, seed=seed)
        n, o, a = spec.n_agents, spec.obs_dim, spec.act_dim
        c = config
        with seeded_init(self.init_seed):
            self.actor = GaussianActor(o + n, a, c.hidden, c.activation, c.layer_norm, c.initial_action_std)
            self.critic = MLP(
                value_input_dim(spec, c.value_input), 1, c.hidden, c.activation, c.layer_norm, orthogonal_init=True
            )
        self.scaling = SharedScaling(o, spec.state_dim, c)
        for shared in (self.actor, self.critic, self.scaling):
            shared.share_memory()
        self.optimizer = SharedAdam([*self.actor.parameters(), *self.critic.parameters()], lr=c.lr, eps=c.adam_eps)
        self.env_factory = env_factory
        self.num_workers = c.num_workers or default_worker_count()
        self._context = worker_context()
        self.env_steps = self._context.Value("q", 0)  # the shared step counter, every worker's steps
        self.scaling_lock = self._context.Lock()  # workers merge into the shared statistics one at a time
        self.processes: list = []
        self._commands: list = []
        self._replies: Any = None
        self._finalizer: weakref.finalize | None = None
        self.last_workers: list[dict[str, Any]] = []  # per-worker statistics of the last call

    # ------------------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, obs: torch.Tensor, state: torch.Tensor | None, *, deterministic: bool) -> torch.Tensor:
        """obs [B, N, O] -> a [B, N, A] = clip(mu(o_i, e_i)) (deterministic) or clip(u), u ~ pi."""
        x = actor_input(self.scaling.observations(obs))
        if deterministic:
            return self.actor.mean(x).clamp(-1.0, 1.0)
        u, _ = self.actor.sample(x, self.generator)
        return u.clamp(-1.0, 1.0)

    def record(self, before: StepResult, actions: torch.Tensor, after: StepResult) -> None:
        """Nothing to store: the workers collect their own experience."""

    def ready(self) -> bool:
        return True

    # ------------------------------------------------------------------------ workers

    def _start_workers(self) -> None:
        if self.processes:
            return
        if self.env_factory is None:
            raise RuntimeError(
                "MA-A3C's workers build their own environments: pass env_factory "
                "(a picklable callable, env_factory(seed=s) -> env) or train it with the Trainer"
            )
        self._replies = self._context.Queue()
        for rank in range(self.num_workers):
            setup = WorkerSetup(
                rank,
                self.spec,
                self.config,
                self.env_factory,
                env_seed=derive_seed(self.seed, 20, rank),
                noise_seed=derive_seed(self.seed, 21, rank),
            )
            commands = self._context.SimpleQueue()
            process = self._context.Process(
                target=worker_main,
                name=f"maa3c-worker-{rank}",
                daemon=True,
                args=(
                    setup,
                    self.actor,
                    self.critic,
                    self.optimizer,
                    self.scaling,
                    self.scaling_lock,
                    self.env_steps,
                    commands,
                    self._replies,
                ),
            )
            process.start()
            self.processes.append(process)
            self._commands.append(commands)
        self._finalizer = weakref.finalize(self, _stop_workers, self.processes, self._commands)

    def close(self) -> None:
        """End the worker processes (a later `collect` starts new ones, with fresh environments)."""
        if self._finalizer is not None:
            self._finalizer()
        self.processes, self._commands, self._finalizer = [], [], None

    def _reply(self) -> dict[str, Any]:
        deadline = time.monotonic() + self.config.worker_timeout_s
        while True:
            try:
                reply = self._replies.get(timeout=1.0)
                break
            except queue.Empty:
                dead = [p.name for p in self.processes if not p.is_alive()]
                if dead or time.monotonic() > deadline:
                    self.close()
                    raise RuntimeError(
                        f"MA-A3C workers {dead} died"
                        if dead
                        else f"no MA-A3C worker replied within {self.config.worker_timeout_s} s"
                    ) from None
        if "error" in reply:
            self.close()
            raise RuntimeError(f"MA-A3C worker {reply['rank']} failed:\n{reply['error']}")
        return reply

    def collect(self, env: BatchedMultiAgentEnv | None, max_env_steps: int) -> Collected:
        """Run the workers until `max_env_steps` more transitions are collected, learning as they go."""
        if self.env_factory is None and env is not None:
            self.env_factory = EnvCopies(env)
        self._start_workers()
        start = self.env_steps.value
        for commands in self._commands:
            commands.put(start + max_env_steps)
        replies = sorted((self._reply() for _ in self.processes), key=lambda r: r["rank"])
        self.last_workers = [{k: v for k, v in r.items() if k not in ("sums", "episodes")} for r in replies]
        updates = sum(r["updates"] for r in replies)
        self.updates += updates
        metrics: dict[str, float] = {}
        for r in replies:
            for key, total in r["sums"].items():
                metrics[key] = metrics.get(key, 0.0) + total / max(updates, 1)
        metrics["action_std"] = self.actor.log_std.exp().mean().item()
        return Collected(
            env_steps=self.env_steps.value - start,
            updates=updates,
            episodes=[e for r in replies for e in r["episodes"]],
            metrics=metrics,
        )

    def update(self) -> dict[str, float]:
        """`steps_per_update` environment steps of asynchronous training, on `env_factory`'s environments."""
        return self.collect(None, self.config.steps_per_update).metrics

    # ------------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "env_steps": self.env_steps.value}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Copies into the shared tensors; running workers are ended first (their optimiser state
        would be stale) and restart, with fresh environments, at the next call. A checkpoint from
        before `normalize_observations` / `normalize_rewards` existed loads with empty statistics."""
        self.close()
        super().load_state_dict(state)
        self.env_steps.value = int(state["env_steps"])


__all__ = [
    "MAA3C",
    "MAA3CConfig",
    "SharedAdam",
    "SharedScaling",
    "EnvCopies",
    "a3c_loss",
    "n_step_returns",
    "default_worker_count",
]
