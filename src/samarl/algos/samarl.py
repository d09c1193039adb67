"""SA-MARL, off-policy (`samarl_offpolicy`): Scene-Adaptive MARL with a dual-path Q critic.

The package's SA-MARL is the on-policy form, `samarl` (samarl.algos.samarl_ppo), which learns the
tracking task; this off-policy form is the paper's literal one (Q values, replay) and is kept for
comparison: on the tracking task it does not learn to track (docs/sa-marl-offpolicy.md, docs/learning.md).

Tian, Wang, Lin, Han, Zhu, Liu, Zhu. "Multi-AUV Ad-hoc Networks-Based Multi-Target Tracking Based
on Scene-Adaptive Embodied Intelligence", section "Proposed Scene-Adaptive MARL Algorithm"
(docs/sa-marl.md). The paper gives the four steps and the fusion equation, no formulas for the losses;
they are written out below from TD3 / SAC, each choice stated. Centralised training at
the cluster head, decentralised execution on every AUV. The critic side runs four steps, each one
method below, in the paper's order:

1. State representation (`DualPathCritic.represent`): an MLP maps agent i's critic input to a
   latent z_i.
2. Scene identification (`DualPathCritic.identify_scene`, `SAMARL.scene_weights`): a head on z_i
   gives softmax weights (a_0, ..., a_3) over the scenes of docs/environment.md: Scenes; the dominant scene is the
   argmax. An auxiliary cross-entropy against the environment's labels trains it
   (`SAMARL.scene_identification_loss`).
3. Dual-path critics (`DualPathCritic.values`, `read_paths`): a scene critic with one output head
   per scene, read at the dominant scene and trained on the scene reward; a general critic
   trained on the general reward. Both attend over the agents' (z, a) restricted by the
   communication topology, both have twin copies (clipped double-Q). All four members
   (scene x 2, general x 2) are one batched ensemble.
4. Dynamic fusion (`SAMARL.fusion_weight`, `SAMARL.actor_loss`):
       Q = (1 - w) Q_general + w Q_scene,   w in [0, 1] from the scene weights,
   the value the actor maximises.

Under it the update rule is SAC (Haarnoja et al. 2018: tanh-Gaussian actor, entropy bonus, tuned
temperature; the default, chosen by measurement) or TD3 (Fujimoto et al. 2018: target smoothing,
delayed actor), `update_rule`.

Choices (docs/sa-marl-offpolicy.md gives the reasons and the measurements):
- Critic input of agent i: [o_i, e_i, x] (its local observation, its one-hot id, the global
  state x, docs/environment.md); its action a_i joins after the encoder, so the scene is identified from the
  state alone. Other agents' (z_j, a_j) reach agent i's values only through the attention.
- The scene head used in the TD update is the *predicted* dominant scene (the online head at s,
  the target head at s'), the same head the actor reads; the labels only train the identification.
- The actor, shared by all agents with the agent id appended, is evaluated for every agent at
  once and the fused value's gradient flows through every agent's action (a centralised policy
  gradient as in FACMAC, Peng et al. 2021), one critic call instead of N.
- Without scene identification (`scene_identification = false`, or a task without scene labels
  such as MPE, n_scenes = 0) the scene critic has a single head and w is the fixed `fusion_weight`.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import torch
import torch.nn.functional as F
from pydantic import Field, model_validator
from torch import nn

from samarl.algos.core.agents import append_agent_id
from samarl.algos.core.base import OffPolicyAlgorithm, frozen, optimizer_step
from samarl.algos.core.config import OffPolicyConfig
from samarl.algos.core.entropy import EntropyTemperature
from samarl.algos.core.networks import (
    MLP,
    DeterministicTanhPolicy,
    EnsembleLinear,
    EnsembleMLP,
    RelationalEncoder,
    TanhGaussianPolicy,
    activation_module,
)
from samarl.algos.core.replay import TransitionBatch
from samarl.algos.core.seeding import seeded_init
from samarl.algos.core.targets import make_target, soft_update
from samarl.env.spec import EnvSpec

# ---------------------------------------------------------------------------- configuration


class SAMARLConfig(OffPolicyConfig):
    # Update rule under the dual-path critic.
    update_rule: Literal["td3", "sac"] = Field(
        "sac", description="TD3-style (deterministic) or SAC-style (soft) updates"
    )
    # Step 1: state representation.
    latent_dim: int = Field(64, ge=1, description="size of z_i")
    encoder_hidden: tuple[int, ...] = Field((64,), min_length=1, description="hidden widths of the encoder MLP")
    # Step 2: scene identification.
    scene_identification: bool = Field(True, description="scene head on z_i; off: one scene head, w = fusion_weight")
    scene_loss_weight: float = Field(0.1, ge=0.0, description="weight of the auxiliary cross-entropy on scene labels")
    # Step 3: dual-path critics.
    relational: bool = Field(
        True, description="attention over agents restricted by the topology; off: own (z_i, a_i) only"
    )
    critic_dim: int = Field(32, ge=1, description="width of the (z, a) embedding and of the attention")
    n_heads: int = Field(4, ge=1, description="attention heads")
    critic_hidden: tuple[int, ...] = Field((64,), description="hidden widths of each critic head after the attention")
    # Step 4: dynamic fusion.
    fusion: Literal["dominant", "fixed", "learned"] = Field("dominant", description="how w is obtained")
    fusion_weight: float = Field(
        0.5, ge=0.0, le=1.0, description="w for fusion = fixed, and without scene identification"
    )
    fusion_weight_range: tuple[float, float] = Field(
        (0.25, 0.75),
        description="fusion = dominant: w runs from the first value (uniform weights) to the second (one-hot)",
    )
    # TD3-style.
    exploration_noise: float = Field(0.1, ge=0.0, description="std of the Gaussian action noise (td3)")
    target_noise: float = Field(0.2, ge=0.0, description="sigma~ of target policy smoothing (td3)")
    target_noise_clip: float = Field(0.5, ge=0.0, description="smoothing noise clipped to [-c, c] (td3)")
    policy_delay: int = Field(2, ge=1, description="critic updates per actor and target update (td3)")
    # SAC-style.
    init_alpha: float = Field(0.1, gt=0.0, description="initial entropy temperature (sac)")
    alpha_lr: float = Field(3e-4, gt=0.0, description="learning rate of log alpha (sac)")
    target_entropy: float | None = Field(None, description="entropy target per agent; None: -act_dim (sac)")

    @model_validator(mode="after")
    def _check(self) -> "SAMARLConfig":
        lo, hi = self.fusion_weight_range
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(f"fusion_weight_range={self.fusion_weight_range} must satisfy 0 <= low <= high <= 1")
        if self.critic_dim % self.n_heads:
            raise ValueError(f"critic_dim={self.critic_dim} must be divisible by n_heads={self.n_heads}")
        return self


# ---------------------------------------------------------------------------- the critic (steps 1-3)

SCENE, GENERAL = slice(0, 2), slice(2, 4)
"""Ensemble members of `DualPathCritic`: 0, 1 the scene critic's twins; 2, 3 the general critic's."""


class StateEncoder(nn.Module):
    """Step 1's MLP, z_i = MLP([o_i, e_i, x]), with its first layer written as two:
        W [o_i, e_i, x] + b = W_local [o_i, e_i] + (W_state x + b),
    the same function, but W_state x is computed once per environment instead of once per agent
    (the global state is most of the input: 385 of 457 numbers for 12v4)."""

    def __init__(
        self,
        local_dim: int,
        state_dim: int,
        latent_dim: int,
        hidden: tuple[int, ...],
        activation: str,
        layer_norm: bool,
    ) -> None:
        super().__init__()
        self.local = nn.Linear(local_dim, hidden[0], bias=False)
        self.state = nn.Linear(state_dim, hidden[0])
        self.norm = nn.LayerNorm(hidden[0]) if layer_norm else nn.Identity()
        self.act = activation_module(activation)
        self.rest = MLP(hidden[0], latent_dim, hidden[1:], activation, layer_norm)

    def forward(self, obs: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """obs [B, N, O], state [B, S] -> z [B, N, Z]."""
        h = self.local(append_agent_id(obs)) + self.state(state)[:, None, :]  # [B, N, H]
        return self.rest(self.act(self.norm(h)))


class DualPathCritic(nn.Module):
    """Steps 1-3 for all agents of a batch: encoder, scene head, and the four critic members
    (scene and general paths, twin copies each) as one ensemble.

    Member k of the ensemble computes, for every agent i,
        u_i^k = act(W_k [z_i, a_i] + b_k)                         [4, B, N, D]
        m_i^k = sum_j alpha_ij^k V_k u_j^k, over j that i hears    (RelationalEncoder, Vaswani et al. 2017)
        Q^k_i = MLP_k([u_i^k, m_i^k])                             [4, B, N, K]
    with K = number of scene heads; the general members read output 0 only (their other K - 1
    outputs stay unused so that all four members share one shape and one batched call).
    """

    def __init__(self, spec: EnvSpec, n_scene_heads: int, identify: bool, config: SAMARLConfig) -> None:
        super().__init__()
        c, n = config, spec.n_agents
        self.n_scene_heads, self.relational = n_scene_heads, c.relational
        # Step 1: [o_i, e_i, x] -> z_i
        self.encoder = StateEncoder(
            spec.obs_dim + n, spec.state_dim, c.latent_dim, c.encoder_hidden, c.activation, c.layer_norm
        )
        # Step 2: z_i -> logits of (a_0, ..., a_{K-1})
        self.scene_head = nn.Linear(c.latent_dim, n_scene_heads) if identify else None
        # Step 3: four members over (z_i, a_i)
        self.embed = EnsembleLinear(4, c.latent_dim + spec.act_dim, c.critic_dim)
        self.attention = RelationalEncoder(c.critic_dim, c.n_heads, n_members=4)
        self.heads = EnsembleMLP(4, 2 * c.critic_dim, n_scene_heads, c.critic_hidden, c.activation, c.layer_norm)
        self.act = activation_module(c.activation)

    def represent(self, obs: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Step 1, z_i = MLP(o_i, e_i, x): obs [B, N, O], state [B, S] -> z [B, N, Z]."""
        return self.encoder(obs, state)

    def identify_scene(self, z: torch.Tensor) -> torch.Tensor | None:
        """Step 2, the logits of the scene weights: z [B, N, Z] -> [B, N, K] (None without the head)."""
        return None if self.scene_head is None else self.scene_head(z)

    def values(self, z: torch.Tensor, actions: torch.Tensor, topology: torch.Tensor | None) -> torch.Tensor:
        """Step 3, every head of every member: z [B, N, Z], actions [B, N, A], topology [B, N, N]
        (i hears j; None: every agent) -> Q [4, B, N, K]. Without `relational` each agent attends to itself only."""
        u = self.act(self.embed.forward_shared(torch.cat([z, actions], dim=-1)))  # [4, B, N, D]
        if not self.relational:
            n = z.shape[1]
            topology = torch.eye(n, dtype=torch.bool, device=z.device).expand(z.shape[0], n, n)
        m = self.attention(u, topology)  # [4, B, N, D]
        return self.heads(torch.cat([u, m], dim=-1))


def read_paths(q: torch.Tensor, scene: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 3's readout: q [4, B, N, K], dominant scene [B, N] ->
    (Q_scene [2, B, N], the scene twins read at the dominant scene's head;
     Q_general [2, B, N], the general twins' single output)."""
    q_scene = q[SCENE].gather(-1, scene[None, :, :, None].expand(2, *scene.shape, 1)).squeeze(-1)
    return q_scene, q[GENERAL, :, :, 0]


# ---------------------------------------------------------------------------- the algorithm


class SAMARL(OffPolicyAlgorithm):
    name: ClassVar[str] = "samarl_offpolicy"
    config_class: ClassVar[type[SAMARLConfig]] = SAMARLConfig
    needs_extras: ClassVar[tuple[str, ...]] = ("reward_scene", "reward_general")
    reads_extras: ClassVar[tuple[str, ...]] = ("scene", "topology")
    config: SAMARLConfig

    def __init__(
        self, spec: EnvSpec, config: SAMARLConfig, *, device: torch.device | str = "cpu", seed: int = 0
    ) -> None:
        super().__init__(spec, config, device=device, seed=seed)
        c, n, o, a = config, spec.n_agents, spec.obs_dim, spec.act_dim
        # Scene identification needs labels to learn from and more than one scene to choose between;
        # a task without them (MPE: n_scenes = 0) runs with one scene head and the fixed w
        # (docs/sa-marl-offpolicy.md, "Tasks without scene labels").
        self.identify = c.scene_identification and spec.n_scenes > 1
        self.n_scene_heads = spec.n_scenes if self.identify else 1
        self.sac = c.update_rule == "sac"
        with seeded_init(self.init_seed):
            if self.sac:
                self.actor = TanhGaussianPolicy(o + n, a, c.hidden, c.activation, c.layer_norm).to(self.device)
            else:
                self.actor = DeterministicTanhPolicy(o + n, a, c.hidden, c.activation, c.layer_norm).to(self.device)
            self.critic = DualPathCritic(spec, self.n_scene_heads, self.identify, c).to(self.device)
            # fusion = learned: w = sigmoid(v . (a_0..a_{K-1}) + b), zero-initialised (w = 0.5).
            self.fusion_gate = nn.Linear(self.n_scene_heads, 1).to(self.device) if c.fusion == "learned" else None
            if self.fusion_gate is not None:
                nn.init.zeros_(self.fusion_gate.weight)
                nn.init.zeros_(self.fusion_gate.bias)
        self.critic_target = make_target(self.critic)
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr)
        self.critic_optim = torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr)
        checkpointed = ["actor", "critic", "critic_target", "actor_optim", "critic_optim"]
        if self.sac:
            # SAC's alpha = exp(log_alpha), tuned toward the entropy target (Haarnoja et al. 2018b, §5)
            target_entropy = -float(a) if c.target_entropy is None else c.target_entropy
            self.alpha = EntropyTemperature(c.init_alpha, target_entropy).to(self.device)
            self.alpha_optim = torch.optim.Adam(self.alpha.parameters(), lr=c.alpha_lr)
            checkpointed += ["alpha", "alpha_optim"]
        else:
            self.actor_target = make_target(self.actor)
            checkpointed += ["actor_target"]
        if self.fusion_gate is not None:
            self.fusion_optim = torch.optim.Adam(self.fusion_gate.parameters(), lr=c.actor_lr)
            checkpointed += ["fusion_gate", "fusion_optim"]
        self.checkpointed = tuple(checkpointed)

    # ------------------------------------------------------------------------ networks as math

    def policy(
        self, actor: nn.Module, obs: torch.Tensor, deterministic: bool = False, eps: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The shared actor on every agent's local observation: obs [B, N, O] ->
        (a [B, N, A], log pi(a_i | o_i) [B, N] for SAC, None for TD3)."""
        x = append_agent_id(obs)
        if self.sac:
            return actor(x, self.generator, deterministic, eps)
        return actor(x), None

    def scene_weights(self, critic: DualPathCritic, z: torch.Tensor) -> torch.Tensor:
        """Step 2, (a_0, ..., a_{K-1}) = softmax(head(z_i)): z [B, N, Z] -> [B, N, K].
        Without scene identification there is one scene, with weight 1."""
        logits = critic.identify_scene(z)
        if logits is None:
            return torch.ones(*z.shape[:2], 1, device=z.device)
        return logits.softmax(dim=-1)

    def fusion_weight(self, weights: torch.Tensor) -> torch.Tensor:
        """Step 4's w in [0, 1] from the scene weights [B, N, K] -> [B, N].

        dominant: the dominant weight a_max lies in [1/K, 1]; rescaled to the confidence
                  c = (a_max - 1/K) / (1 - 1/K) in [0, 1] and mapped onto fusion_weight_range,
                  w = w_lo + (w_hi - w_lo) c: an ambiguous scene leans on the general critic,
                  a clear one on the scene critic;
        fixed:    w = fusion_weight;
        learned:  w = sigmoid(v . a + b), trained by the actor loss.
        Without scene identification `dominant` has no weights to read and uses fusion_weight."""
        c = self.config
        if c.fusion == "learned":
            return torch.sigmoid(self.fusion_gate(weights)).squeeze(-1)
        if c.fusion == "fixed" or not self.identify:
            return torch.full(weights.shape[:-1], c.fusion_weight, device=weights.device)
        k = weights.shape[-1]
        confidence = (weights.max(dim=-1).values - 1.0 / k) / (1.0 - 1.0 / k)
        lo, hi = c.fusion_weight_range
        return (lo + (hi - lo) * confidence).clamp(0.0, 1.0)

    # ------------------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, obs: torch.Tensor, state: torch.Tensor | None, *, deterministic: bool) -> torch.Tensor:
        """obs [B, N, O] -> a [B, N, A] in [-1, 1]. TD3: mu(o) (+ sigma eps when exploring);
        SAC: tanh(mean) when deterministic, a sample of pi(. | o) otherwise."""
        obs = self.actor_obs(obs.to(self.device))
        stochastic = self.sac and not deterministic
        action, _ = self.policy(self.actor, obs, deterministic, self.exploration_eps(obs) if stochastic else None)
        if deterministic or self.sac:
            return action
        eps = self.action_noise.sample(action.shape)
        return (action + self.config.exploration_noise * eps).clamp(-1.0, 1.0)

    @torch.no_grad()
    def identify_scenes(self, obs: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """The trained scene weights for scoring the identification against the labels
        (confusion matrix): obs [B, N, O], state [B, S] -> [B, N, K]."""
        obs, state = self.actor_obs(obs.to(self.device)), state.to(self.device)
        if self.input_norm is not None:
            state = self.input_norm["state"].normalize(state)
        return self.scene_weights(self.critic, self.critic.represent(obs, state))

    # ------------------------------------------------------------------------ losses (paper order)

    def scene_identification_loss(self, logits: torch.Tensor | None, labels: torch.Tensor | None) -> torch.Tensor:
        """Step 2's auxiliary loss: scene_loss_weight * CE(softmax(head(z_i)), label_i), averaged over
        the agents that carry a label (labels >= 0). logits [B, N, K], labels [B, N] (None: a task
        without scene labels)."""
        if logits is None or labels is None or not bool((labelled := labels >= 0).any()):
            return torch.zeros((), device=self.device)
        return self.config.scene_loss_weight * F.cross_entropy(logits[labelled], labels[labelled])

    def target_actions(self, next_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """a'_j for the TD targets: [B, N, A] (and log pi(a'_j | o'_j) [B, N] for SAC).
        TD3: a' = clip(mu'(o') + clip(eps, -c, c), -1, 1), eps ~ N(0, sigma~^2)  (Fujimoto et al. 2018, §5.3);
        SAC: a' ~ pi(. | o'), the current policy                              (Haarnoja et al. 2018, eq. 3)."""
        if self.sac:
            return self.policy(self.actor, next_obs)
        a, _ = self.policy(self.actor_target, next_obs)
        eps = torch.randn(a.shape, generator=self.generator, device=self.device) * self.config.target_noise
        clip = self.config.target_noise_clip
        return (a + eps.clamp(-clip, clip)).clamp(-1.0, 1.0), None

    @torch.no_grad()
    def td_targets(self, batch: TransitionBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """Step 3's targets, one per path, with clipped double-Q (Fujimoto et al. 2018, §4.2):
            y_scene,i   = r_scene,i   + gamma (1 - d) [ min_k Q'_scene,k(s', a')[sigma'_i] - alpha log pi(a'_i | o'_i) ]
            y_general,i = r_general,i + gamma (1 - d) [ min_k Q'_general,k(s', a')        - alpha log pi(a'_i | o'_i) ]
        sigma'_i = argmax of the target scene head at s'; the entropy term only for SAC, in both
        paths so that the fused value (1 - w) Q_general + w Q_scene carries it once.
        Returns ([B, N], [B, N])."""
        next_actions, next_log_prob = self.target_actions(batch.next_obs)
        z_next = self.critic_target.represent(batch.next_obs, batch.next_state)
        scene_next = self.scene_weights(self.critic_target, z_next).argmax(dim=-1)  # [B, N]
        q_scene, q_general = read_paths(
            self.critic_target.values(z_next, next_actions, batch.extras.get("next_topology")), scene_next
        )
        v_scene, v_general = q_scene.min(dim=0).values, q_general.min(dim=0).values  # [B, N]
        if self.sac:
            entropy_bonus = -self.alpha() * next_log_prob
            v_scene, v_general = v_scene + entropy_bonus, v_general + entropy_bonus
        discount = self.bootstrap_discount(batch)  # [B, 1]
        return batch.extras["reward_scene"] + discount * v_scene, batch.extras["reward_general"] + discount * v_general

    def critic_loss(self, batch: TransitionBatch) -> tuple[torch.Tensor, dict[str, float]]:
        """Steps 1-3 trained together:
            L = sum_k E[(Q_scene,k(s, a)[sigma_i] - y_scene,i)^2] + sum_k E[(Q_general,k(s, a) - y_general,i)^2]
                + scene_loss_weight * CE(head(z_i), label_i),
        sigma_i = argmax of the online scene head at s (the head the actor reads). The encoder gets
        gradients from all four members and the auxiliary loss."""
        y_scene, y_general = self.td_targets(batch)
        z = self.critic.represent(batch.obs, batch.state)  # [B, N, Z]
        logits = self.critic.identify_scene(z)
        scene = self.scene_weights(self.critic, z).argmax(dim=-1).detach()  # [B, N]
        q_scene, q_general = read_paths(
            self.critic.values(z, batch.actions, batch.extras.get("topology")), scene
        )  # [2, B, N] each
        td_loss = ((q_scene - y_scene) ** 2).mean(dim=(1, 2)).sum() + ((q_general - y_general) ** 2).mean(
            dim=(1, 2)
        ).sum()
        labels = batch.extras.get("scene")
        scene_loss = self.scene_identification_loss(logits, labels)
        metrics = {
            "critic_td_loss": td_loss.item(),
            "scene_loss": scene_loss.item(),
            "q_scene_mean": q_scene.mean().item(),
            "q_general_mean": q_general.mean().item(),
        }
        labelled = labels >= 0 if labels is not None else None
        if self.identify and labelled is not None and bool(labelled.any()):
            metrics["scene_accuracy"] = (scene[labelled] == labels[labelled]).float().mean().item()
        return td_loss + scene_loss, metrics

    def actor_loss(self, batch: TransitionBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Step 4, the fused value the shared actor maximises:
            Q_i = (1 - w_i) Q_general(s, a^pi)_i + w_i Q_scene(s, a^pi)_i[sigma_i],   a^pi_j = pi(o_j) for every j,
            TD3: L = -E[Q_i] with member 1 of each path (Fujimoto et al. 2018, Algorithm 1);
            SAC: L = E[alpha log pi(a^pi_i | o_i) - Q_i] with the min over the twins (Haarnoja et al. 2018, eq. 7).
        The critic's weights are frozen; the gradient reaches the actor through every agent's action
        (and the fusion gate's parameters when fusion = learned).
        Returns (loss, w [B, N], log pi [B, N] or None)."""
        with torch.no_grad():
            z = self.critic.represent(batch.obs, batch.state)
            weights = self.scene_weights(self.critic, z)  # [B, N, K]
        scene = weights.argmax(dim=-1)
        w = self.fusion_weight(weights)  # [B, N]
        actions, log_prob = self.policy(self.actor, batch.obs)
        with frozen(self.critic):
            q_scene, q_general = read_paths(self.critic.values(z, actions, batch.extras.get("topology")), scene)
        if self.sac:
            q_scene, q_general = q_scene.min(dim=0).values, q_general.min(dim=0).values
        else:
            q_scene, q_general = q_scene[0], q_general[0]
        q = (1.0 - w) * q_general + w * q_scene  # Q = (1 - w) Q_general + w Q_scene
        if self.sac:
            return (self.alpha().detach() * log_prob - q).mean(), w, log_prob
        return -q.mean(), w, None

    def alpha_loss(self, log_prob: torch.Tensor) -> torch.Tensor:
        """SAC's temperature: J(alpha) = E[-alpha (log pi(a|o) + H_target)]   (Haarnoja et al. 2018b, eq. 18),
        written on log alpha for a better-conditioned step: its gradient in log alpha is
        -(log pi + H_target), without the factor alpha of `EntropyTemperature.loss` (MASAC's form)."""
        return -(self.alpha.log_alpha * (log_prob.detach() + self.alpha.target_entropy)).mean()

    # ------------------------------------------------------------------------ update

    def actor_update_due(self) -> bool:
        """TD3 delays the actor and target updates by `policy_delay` (Fujimoto et al. 2018, §5.2); SAC does not."""
        return self.sac or self.updates % self.config.policy_delay == 0

    def update(self) -> dict[str, float]:
        c = self.config
        batch = self.sample()
        critic_loss, metrics = self.critic_loss(batch)
        metrics["critic_loss"] = critic_loss.item()
        metrics["critic_grad_norm"] = optimizer_step(
            self.critic_optim, critic_loss, self.critic.parameters(), c.max_grad_norm
        )
        if self.actor_update_due():
            actor_loss, w, log_prob = self.actor_loss(batch)
            metrics["actor_loss"] = actor_loss.item()
            metrics["fusion_weight_mean"] = w.mean().item()
            if self.fusion_gate is not None:
                self.fusion_optim.zero_grad(set_to_none=True)
            metrics["actor_grad_norm"] = optimizer_step(
                self.actor_optim, actor_loss, self.actor.parameters(), c.max_grad_norm
            )
            if self.fusion_gate is not None:
                self.fusion_optim.step()
            if self.sac:
                alpha_loss = self.alpha_loss(log_prob)
                optimizer_step(self.alpha_optim, alpha_loss, self.alpha.parameters(), None)
                metrics["alpha"] = self.alpha().item()
                metrics["entropy"] = -log_prob.mean().item()
            else:
                soft_update(self.actor_target, self.actor, c.tau)
            # theta' <- tau theta + (1 - tau) theta'
            soft_update(self.critic_target, self.critic, c.tau)
        self.updates += 1
        return metrics
