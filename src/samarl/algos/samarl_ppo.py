"""SA-MARL on the batched on-policy core: the paper's four critic-side steps as value functions.

Tian, Wang, Lin, Han, Zhu, Liu, Zhu, "Multi-AUV Ad-hoc Networks-Based Multi-Target Tracking Based
on Scene-Adaptive Embodied Intelligence", section "Proposed Scene-Adaptive MARL Algorithm". The
paper fuses two action values, Q = (1 - w) Q_general + w Q_scene. On an on-policy core the critics
are state values and the fusion acts where the actor reads the critic, on the advantages:

1. State representation (`SceneAdaptiveCritic.represent`): an MLP maps agent i's critic input
   [norm(x), norm(o_i), e_i] (global state, local observation, one-hot id) to a latent z_i; with
   `relational`, z_i also attends over the agents it hears (the communication topology), as a
   residual: z_i <- z_i + Attn(z)_i.
2. Scene identification (`SceneAdaptiveCritic.identify_scene`): a linear head on z_i, softmax
   weights (a_0, ..., a_3) over search, tracking, encirclement and obstacle avoidance; the dominant
   scene is the argmax. An auxiliary cross-entropy against the environment's scene labels trains
   it (`scene_loss_weight`).
3. Dual-path critics (`SceneAdaptiveCritic.values`): a scene value with one head per scene, read
   at the dominant scene and regressed on the returns of the scene reward (tracking, velocity
   consistency, approach shaping); a general value regressed on the returns of the general reward
   (formation, smoothness, safety).
4. Dynamic fusion (`SAMARLPPO.fuse_advantages`): each path's GAE advantage, A_scene and A_general,
   is fused with the weight of the dominant scene,
       A = (1 - w) A_general + w A_scene,   w = w_lo + (w_hi - w_lo) c,
   c = (a_max - 1/K) / (1 - 1/K) the identification's confidence (the off-policy SA-MARL's
   `fusion = "dominant"`); `fusion = "fixed"` uses `fusion_weight`. The actor follows A with
   PPO's clipped surrogate.

The policy is the core's shared Gaussian actor on [norm(o_i), e_i] (decentralised execution).
"""

from __future__ import annotations

from typing import ClassVar, Literal

import torch
import torch.nn.functional as F
from pydantic import Field, model_validator
from torch import nn

from samarl.algos.core.agents import AgentInputs
from samarl.algos.core.networks import MLP, RelationalEncoder, activation_module
from samarl.algos.core.onpolicy import OnPolicyAlgorithm, OnPolicyConfig
from samarl.algos.core.seeding import seeded_init
from samarl.env.spec import EnvSpec, StepResult


class SAMARLPPOConfig(OnPolicyConfig):
    # Step 1: state representation.
    latent_dim: int = Field(128, ge=1, description="size of z_i")
    encoder_hidden: tuple[int, ...] = Field((128,), description="hidden widths of the encoder MLP")
    relational: bool = Field(False, description="z_i attends over the agents it hears (topology), as a residual")
    n_heads: int = Field(4, ge=1, description="attention heads (relational)")
    # Step 2: scene identification.
    scene_identification: bool = Field(True, description="scene head on z_i; off: one scene head, w = fusion_weight")
    scene_loss_weight: float = Field(0.1, ge=0.0, description="weight of the auxiliary cross-entropy on scene labels")
    # Step 3: dual-path critics.
    critic_hidden: tuple[int, ...] = Field((128,), description="hidden widths of each value head after z_i")
    # Step 4: dynamic fusion.
    fusion: Literal["dominant", "fixed"] = Field("dominant", description="how w is obtained")
    fusion_weight: float = Field(
        0.5, ge=0.0, le=1.0, description="w for fusion = fixed, and without scene identification"
    )
    fusion_weight_range: tuple[float, float] = Field(
        (0.25, 0.75),
        description="fusion = dominant: w runs from the first value (uniform weights) to the second (one-hot)",
    )

    @model_validator(mode="after")
    def _check(self) -> "SAMARLPPOConfig":
        lo, hi = self.fusion_weight_range
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(f"fusion_weight_range={self.fusion_weight_range} must satisfy 0 <= low <= high <= 1")
        if self.relational and self.latent_dim % self.n_heads:
            raise ValueError(f"latent_dim={self.latent_dim} must be divisible by n_heads={self.n_heads}")
        return self


class SceneAdaptiveCritic(nn.Module):
    """Steps 1-3: z_i, the scene logits, and the two paths' values."""

    def __init__(self, in_dim: int, n_scenes: int, c: SAMARLPPOConfig) -> None:
        super().__init__()
        self.encoder = nn.Sequential(
            MLP(in_dim, c.latent_dim, c.encoder_hidden, c.activation, orthogonal_init=True),
            activation_module(c.activation),
        )
        self.attention = RelationalEncoder(c.latent_dim, c.n_heads) if c.relational else None
        self.scene_head = nn.Linear(c.latent_dim, n_scenes) if n_scenes else None
        self.scene_value = MLP(c.latent_dim, max(n_scenes, 1), c.critic_hidden, c.activation, orthogonal_init=True)
        self.general_value = MLP(c.latent_dim, 1, c.critic_hidden, c.activation, orthogonal_init=True)

    def represent(self, x: AgentInputs, topology: torch.Tensor | None) -> torch.Tensor:
        """Step 1: x (rows [*, N, D]) -> z [*, N, Z]; with attention, topology [*, N, N] says who hears whom."""
        mlp, activation = self.encoder
        z = activation(mlp.forward_agents(x))
        if self.attention is not None:
            flat = z.reshape(1, -1, *z.shape[-2:])  # [1 (ensemble), worlds, N, Z]
            mask = None if topology is None else topology.reshape(-1, *topology.shape[-2:])
            z = z + self.attention(flat, mask)[0].reshape(z.shape)
        return z

    def identify_scene(self, z: torch.Tensor) -> torch.Tensor | None:
        """Step 2: scene logits [*, N, K], or None without identification."""
        return None if self.scene_head is None else self.scene_head(z)

    def values(self, z: torch.Tensor, dominant: torch.Tensor | None) -> torch.Tensor:
        """Step 3: [V_scene at the dominant scene, V_general], [*, N, 2]."""
        scene = self.scene_value(z)
        scene = scene[..., 0] if dominant is None else scene.gather(-1, dominant.unsqueeze(-1)).squeeze(-1)
        return torch.stack([scene, self.general_value(z).squeeze(-1)], dim=-1)


class SAMARLPPO(OnPolicyAlgorithm):
    name: ClassVar[str] = "samarl"
    config_class: ClassVar[type[SAMARLPPOConfig]] = SAMARLPPOConfig
    channels: ClassVar[tuple[str, ...]] = ("scene", "general")
    needs_extras: ClassVar[tuple[str, ...]] = ("reward_scene", "reward_general")
    reads_extras: ClassVar[tuple[str, ...]] = ("scene", "topology")
    checkpointed = OnPolicyAlgorithm.checkpointed
    config: SAMARLPPOConfig

    def __init__(
        self, spec: EnvSpec, config: SAMARLPPOConfig, *, device: torch.device | str = "cpu", seed: int = 0
    ) -> None:
        super().__init__(spec, config, device=device, seed=seed)
        self.identify = config.scene_identification and spec.n_scenes > 0
        with seeded_init(self.init_seed):
            self.actor = self.build_actor()
            in_dim = spec.state_dim + spec.obs_dim + spec.n_agents
            self.critic = SceneAdaptiveCritic(in_dim, spec.n_scenes if self.identify else 0, config).to(self.device)
        self.build_optimizers()

    def channel_rewards(self, after: StepResult) -> torch.Tensor:
        return torch.stack([after.extras["reward_scene"], after.extras["reward_general"]], dim=-1)

    def critic_forward(self, x, topology):
        z = self.critic.represent(x, topology if self.config.relational else None)
        logits = self.critic.identify_scene(z)
        dominant = None if logits is None else logits.argmax(-1)
        extras = {} if logits is None else {"scene_logits": logits}
        return self.critic.values(z, dominant), extras

    def fusion_weight(self, logits: torch.Tensor | None, rows: int) -> torch.Tensor:
        """Step 4's w [M] from the scene logits [M, K]."""
        c = self.config
        if logits is None or c.fusion == "fixed":
            return torch.full((rows,), c.fusion_weight, device=self.device)
        weights = logits.softmax(-1)
        k = weights.shape[-1]
        confidence = (weights.max(-1).values - 1.0 / k) / (1.0 - 1.0 / k)
        lo, hi = c.fusion_weight_range
        return (lo + (hi - lo) * confidence).clamp(0.0, 1.0)

    def fuse_advantages(self, advantages, extras):
        w = self.fusion_weight(extras.get("scene_logits"), advantages.shape[0])
        return (1.0 - w) * advantages[:, 1] + w * advantages[:, 0]

    def critic_loss(self, values, batch, extras):
        loss = self.value_error(values, batch["old_value"], batch["target"])
        stats: dict[str, torch.Tensor] = {}
        logits = extras.get("scene_logits")
        labels = batch.get("scene")
        if logits is not None and labels is not None and self.config.scene_loss_weight > 0:
            labelled = labels >= 0
            ce = F.cross_entropy(logits[labelled], labels[labelled]) if bool(labelled.any()) else loss.new_zeros(())
            loss = loss + self.config.scene_loss_weight * ce
            with torch.no_grad():
                stats = {"scene_loss": ce, "scene_accuracy": (logits.argmax(-1) == labels)[labelled].float().mean()}
        return loss, stats
