"""Network building blocks shared by every algorithm.

- `MLP`: the plain multilayer perceptron.
- `EnsembleLinear` / `EnsembleMLP`: E independent networks evaluated as one batched matrix
  product (`torch.baddbmm`), so twin critics (TD3's clipped double-Q) and SA-MARL's dual-path
  critics cost one call instead of E. See docs/algorithms-core.md for the measured speed-up.
- `RelationalEncoder`: multi-head attention over the agents of one environment, restricted by
  the communication topology (agent i attends to j only where topology[b, i, j]; always to
  itself). It takes the same ensemble axis, so E relational critics are also one call.
- `DeterministicTanhPolicy`, `TanhGaussianPolicy`: actor heads for actions in [-1, 1].

Shapes: E ensemble members, B batch rows (any number of leading axes where stated), N agents.
"""

from __future__ import annotations

import math
from typing import Literal, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from samarl.algos.core.agents import AgentInputs

Activation = Literal["relu", "tanh", "elu", "gelu", "silu", "leaky_relu"]

_ACTIVATIONS: dict[str, type[nn.Module]] = {
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "elu": nn.ELU,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
    "leaky_relu": nn.LeakyReLU,
}

_GAINS = {"relu": math.sqrt(2.0), "tanh": 5.0 / 3.0, "leaky_relu": math.sqrt(2.0)}


def activation_module(name: str) -> nn.Module:
    try:
        return _ACTIVATIONS[name]()
    except KeyError:
        raise ValueError(f"unknown activation {name!r}; allowed: {', '.join(_ACTIVATIONS)}") from None


# --------------------------------------------------------------------------------------------
# Plain MLP
# --------------------------------------------------------------------------------------------


class MLP(nn.Module):
    """in_dim -> hidden[0] -> ... -> hidden[-1] -> out_dim, activation after every hidden layer.

    `layer_norm` puts a LayerNorm before each hidden activation. `orthogonal_init` uses
    orthogonal weights with the activation's gain and zero biases (the PPO convention,
    Engstrom et al. 2020); `output_gain` scales the last layer (e.g. 0.01 for policy logits).
    Without it, PyTorch's default (Kaiming-uniform) initialisation is kept.
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        hidden: Sequence[int] = (64, 64),
        activation: Activation = "relu",
        layer_norm: bool = False,
        orthogonal_init: bool = False,
        output_gain: float = 1.0,
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        widths = [in_dim, *hidden]
        for w_in, w_out in zip(widths[:-1], widths[1:]):
            linear = nn.Linear(w_in, w_out)
            if orthogonal_init:
                nn.init.orthogonal_(linear.weight, gain=_GAINS.get(activation, 1.0))
                nn.init.zeros_(linear.bias)
            layers.append(linear)
            if layer_norm:
                layers.append(nn.LayerNorm(w_out))
            layers.append(activation_module(activation))
        last = nn.Linear(widths[-1], out_dim)
        if orthogonal_init:
            nn.init.orthogonal_(last.weight, gain=output_gain)
            nn.init.zeros_(last.bias)
        elif output_gain != 1.0:
            with torch.no_grad():
                last.weight.mul_(output_gain)
                last.bias.mul_(output_gain)
        layers.append(last)
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def forward_agents(self, inputs: AgentInputs) -> torch.Tensor:
        """self(inputs.concatenated()) without the concatenation: [*, N, out].

        The first layer is split along its input, W [x, y_i] + b = W_x x + (W_y y_i + b), and W_x x
        is computed once per world and broadcast over the N agents (hand-written: no torch layer
        takes a broadcast operand, and the concatenated input costs N times the memory and the
        first layer's time). The parameters are the plain MLP's, so checkpoints are the same."""
        first = self.net[0]
        s = inputs.shared.shape[-1]
        h = F.linear(inputs.own, first.weight[:, s:], first.bias) + F.linear(
            inputs.shared, first.weight[:, :s]
        ).unsqueeze(-2)
        return self.net[1:](h)


# --------------------------------------------------------------------------------------------
# Ensembles: E networks, one batched call
# --------------------------------------------------------------------------------------------


class EnsembleLinear(nn.Module):
    """E independent linear layers: y[e] = x[e] @ weight[e] + bias[e].

    weight [E, in, out], bias [E, 1, out]. `forward` takes one input per member [E, *batch, in];
    `forward_shared` takes one input for all members [*batch, in].
    Each member is initialised exactly like a fresh `nn.Linear(in, out)` (Kaiming-uniform with
    a = sqrt(5), bias uniform in ±1/sqrt(in)), so an ensemble of E is statistically E separate
    layers.
    """

    def __init__(self, n_members: int, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.n_members, self.in_dim, self.out_dim = n_members, in_dim, out_dim
        self.weight = nn.Parameter(torch.empty(n_members, in_dim, out_dim))
        self.bias = nn.Parameter(torch.empty(n_members, 1, out_dim))
        bound = 1.0 / math.sqrt(in_dim)
        with torch.no_grad():
            for e in range(n_members):
                # nn.Linear stores [out, in]; initialise that layout so fan-in is right, then transpose.
                w = torch.empty(out_dim, in_dim)
                nn.init.kaiming_uniform_(w, a=math.sqrt(5))
                self.weight[e].copy_(w.T)
            self.bias.uniform_(-bound, bound)

    def forward(self, x: torch.Tensor, members: slice = slice(None)) -> torch.Tensor:
        """x [E', *batch, in] -> [E', *batch, out] for the members selected (default all E)."""
        weight, bias = self.weight[members], self.bias[members]  # [E', in, out], [E', 1, out]
        e = weight.shape[0]
        lead = x.shape[1:-1]
        y = torch.baddbmm(bias, x.reshape(e, -1, self.in_dim), weight)  # [E', M, out]
        return y.reshape(e, *lead, self.out_dim)

    def forward_shared(self, x: torch.Tensor, members: slice = slice(None)) -> torch.Tensor:
        """The same input for every member: x [*batch, in] -> [E', *batch, out].

        One matmul against the members' weights side by side ([in, E'*out]); cheaper than
        copying x E' times."""
        weight, bias = self.weight[members], self.bias[members]
        e = weight.shape[0]
        lead = x.shape[:-1]
        w = weight.permute(1, 0, 2).reshape(self.in_dim, e * self.out_dim)  # [in, E'*out]
        y = x.reshape(-1, self.in_dim) @ w  # [M, E'*out]
        y = y.reshape(-1, e, self.out_dim).transpose(0, 1) + bias  # [E', M, out]
        return y.reshape(e, *lead, self.out_dim)

    @torch.no_grad()
    def load_members(self, linears: Sequence[nn.Linear]) -> "EnsembleLinear":
        """Copy the weights of E separate `nn.Linear` layers into the ensemble."""
        if len(linears) != self.n_members:
            raise ValueError(f"expected {self.n_members} layers, got {len(linears)}")
        for e, lin in enumerate(linears):
            self.weight[e].copy_(lin.weight.T)
            self.bias[e, 0].copy_(lin.bias)
        return self


class EnsembleLayerNorm(nn.Module):
    """LayerNorm over the last axis with a separate affine transform per member."""

    def __init__(self, n_members: int, dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(n_members, 1, dim))
        self.bias = nn.Parameter(torch.zeros(n_members, 1, dim))

    def forward(self, x: torch.Tensor, members: slice = slice(None)) -> torch.Tensor:
        """x [E', *batch, dim] for the members selected."""
        shape = x.shape
        y = F.layer_norm(x.reshape(shape[0], -1, shape[-1]), shape[-1:])
        return (y * self.weight[members] + self.bias[members]).reshape(shape)


class EnsembleMLP(nn.Module):
    """E independent MLPs of the same shape, evaluated together.

    `forward(x)` takes x [E, *batch, in], a different input per member (e.g. SA-MARL's scene and
    general paths); `forward_shared(x)` takes x [*batch, in], the same input for all (e.g. twin
    critics on one (s, a)). Both return [E, *batch, out]. Member e computes exactly what an
    `MLP` with the same weights computes (tested).
    """

    def __init__(
        self,
        n_members: int,
        in_dim: int,
        out_dim: int,
        hidden: Sequence[int] = (64, 64),
        activation: Activation = "relu",
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.n_members, self.in_dim = n_members, in_dim
        widths = [in_dim, *hidden, out_dim]
        self.linears = nn.ModuleList(
            EnsembleLinear(n_members, w_in, w_out) for w_in, w_out in zip(widths[:-1], widths[1:])
        )
        self.norms = nn.ModuleList(EnsembleLayerNorm(n_members, w) for w in hidden) if layer_norm else None
        self.act = activation_module(activation)

    def forward(self, x: torch.Tensor, members: slice = slice(None)) -> torch.Tensor:
        """One input per member: x [E', *batch, in] -> [E', *batch, out] (E' = members selected)."""
        return self._run(self.linears[0](x, members), members)

    def forward_shared(self, x: torch.Tensor, members: slice = slice(None)) -> torch.Tensor:
        """Same input for every member: x [*batch, in] -> [E', *batch, out].

        `members=slice(0, 1)` evaluates the first member only (TD3's actor loss reads Q_1)."""
        return self._run(self.linears[0].forward_shared(x, members), members)

    def _run(self, h: torch.Tensor, members: slice) -> torch.Tensor:
        for k, layer in enumerate(self.linears[1:]):
            if self.norms is not None:
                h = self.norms[k](h, members)
            h = layer(self.act(h), members)
        return h

    @torch.no_grad()
    def load_members(self, mlps: Sequence[MLP]) -> "EnsembleMLP":
        """Copy E separate `MLP`s of the same widths (and layer-norm setting) into the ensemble."""
        linears = [[m for m in mlp.net if isinstance(m, nn.Linear)] for mlp in mlps]
        for k, ens_layer in enumerate(self.linears):
            ens_layer.load_members([layers[k] for layers in linears])
        if self.norms is not None:
            norms = [[m for m in mlp.net if isinstance(m, nn.LayerNorm)] for mlp in mlps]
            for k, ens_norm in enumerate(self.norms):
                for e, member in enumerate(norms):
                    ens_norm.weight[e, 0].copy_(member[k].weight)
                    ens_norm.bias[e, 0].copy_(member[k].bias)
        return self


# --------------------------------------------------------------------------------------------
# Relational attention over agents
# --------------------------------------------------------------------------------------------


class _MaskedSoftmax(torch.autograd.Function):
    """w_ij = exp(s_ij - max_k s_ik) [allowed_ij] / sum_k exp(s_ik - max_k s_ik) [allowed_ik];
    backward: ds = w * (g - sum_j g_j w_j), the softmax Jacobian."""

    @staticmethod
    def forward(ctx, scores: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
        shift = scores.masked_fill(~allowed, float("-inf")).amax(-1, keepdim=True).nan_to_num_(neginf=0.0)
        e = torch.where(allowed, (scores - shift).exp_(), 0.0)
        weights = e.div_(e.sum(-1, keepdim=True).clamp_min_(1e-30))
        ctx.save_for_backward(weights)
        return weights

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        (weights,) = ctx.saved_tensors
        return weights * (grad - (grad * weights).sum(-1, keepdim=True)), None


def masked_softmax(scores: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """Softmax over the last axis of `scores` among the entries where `allowed` (broadcastable
    bool); a row with nothing allowed gets all-zero weights.

    Written out with its gradient because, over rows of a dozen agents, torch's softmax with
    -inf masking cost 29 ms forward and backward on a [4, 256, 4, 12, 12] tensor against 12 ms for
    this (one CPU thread, measured)."""
    return _MaskedSoftmax.apply(scores, allowed)


class RelationalEncoder(nn.Module):
    """Multi-head scaled dot-product attention (Vaswani et al. 2017) over the agents of one
    environment, restricted by a boolean topology mask, with an ensemble axis.

    For agent i, head h:   m_i^h = sum_j alpha_ij^h W_v^h x_j,
                           alpha_ij^h = softmax_j( (W_q^h x_i)·(W_k^h x_j) / sqrt(d_h) )
    taken over the j with mask[b, i, j] (agent i hears j), and always over j = i unless
    `include_self=False` (MAAC attends to the other agents only, Iqbal & Sha 2019); a row with
    nobody to attend to then gets zero attention weights. The output is
    m_i = W_o [m_i^1, ..., m_i^H] + b_o; callers combine it with x_i (concatenate, as MAAC does,
    or add as a residual).

    Without a mask every agent attends to every agent. The mask of the identity makes m_i a
    function of x_i alone: the "no relational attention" ablation (docs/sa-marl.md).

    x [E, B, N, D] (one input per ensemble member) via `forward`, or x [B, N, D] shared by all
    members via `forward_shared`; mask [B, N, N] bool or None; output [E, B, N, D].
    """

    def __init__(self, dim: int, n_heads: int = 4, n_members: int = 1, include_self: bool = True) -> None:
        super().__init__()
        if dim % n_heads:
            raise ValueError(f"dim={dim} must be divisible by n_heads={n_heads}")
        self.dim, self.n_heads, self.n_members, self.include_self = dim, n_heads, n_members, include_self
        self.qkv = EnsembleLinear(n_members, dim, 3 * dim)
        self.out = EnsembleLinear(n_members, dim, dim)

    def forward(
        self,
        x: torch.Tensor,
        mask: torch.Tensor | None = None,
        return_weights: bool = False,
        context: torch.Tensor | None = None,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """`context` [E, B, N, D] (default x): the same agents seen another way; queries come from
        x, keys and values from context. MAAC's policy update uses it so that agent i's own
        (o_i, a_i) carries the gradient while the other agents' actions enter detached."""
        qkv = self.qkv(x)
        if context is not None:
            qkv = torch.cat([qkv[..., : self.dim], self.qkv(context)[..., self.dim :]], dim=-1)
        return self._attend(qkv, mask, return_weights)

    def forward_shared(
        self, x: torch.Tensor, mask: torch.Tensor | None = None, return_weights: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        return self._attend(self.qkv.forward_shared(x), mask, return_weights)

    def _attend(self, qkv: torch.Tensor, mask: torch.Tensor | None, return_weights: bool):
        e, b, n, _ = qkv.shape  # qkv [E, B, N, 3D]
        h, d_h = self.n_heads, self.dim // self.n_heads
        # One copy into [3, E*B*H, N, d_h] so both products are plain 3-D bmm calls.
        q, k, v = qkv.reshape(e, b, n, 3, h, d_h).permute(3, 0, 1, 4, 2, 5).reshape(3, e * b * h, n, d_h)
        scores = torch.bmm(q, k.transpose(1, 2)).view(e, b, h, n, n) / math.sqrt(d_h)  # [E, B, H, N(i), N(j)]
        eye = torch.eye(n, dtype=torch.bool, device=qkv.device)
        allowed = torch.ones(b, n, n, dtype=torch.bool, device=qkv.device) if mask is None else mask.bool()
        allowed = allowed | eye if self.include_self else allowed & ~eye  # [B, N, N]
        weights = masked_softmax(scores, allowed[None, :, None])  # alpha [E, B, H, N, N]
        m = torch.bmm(weights.reshape(e * b * h, n, n), v).view(e, b, h, n, d_h)
        m = m.transpose(2, 3).reshape(e, b, n, self.dim)  # [E, B, N, D]
        m = self.out(m)
        return (m, weights) if return_weights else m


# --------------------------------------------------------------------------------------------
# Policy heads, actions in [-1, 1]
# --------------------------------------------------------------------------------------------


class DeterministicTanhPolicy(nn.Module):
    """mu(x) = tanh(MLP(x)): the deterministic actor of DDPG / MADDPG / MATD3."""

    def __init__(
        self,
        in_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (64, 64),
        activation: Activation = "relu",
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.body = MLP(in_dim, act_dim, hidden, activation, layer_norm)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x [*, in] -> action [*, A] in (-1, 1)."""
        return torch.tanh(self.body(x))


class TanhGaussianPolicy(nn.Module):
    """a = tanh(u), u ~ N(mu(x), sigma(x)^2): the squashed Gaussian actor of SAC
    (Haarnoja et al. 2018, appendix C).

    log pi(a|x) = sum_k [ log N(u_k; mu_k, sigma_k) - log(1 - tanh(u_k)^2) ], with the
    numerically stable log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)).
    log sigma is squashed into [log_std_min, log_std_max] with a tanh (as in CleanRL's SAC).
    """

    def __init__(
        self,
        in_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (64, 64),
        activation: Activation = "relu",
        layer_norm: bool = False,
        log_std_min: float = -5.0,
        log_std_max: float = 2.0,
    ) -> None:
        super().__init__()
        self.act_dim = act_dim
        self.log_std_min, self.log_std_max = log_std_min, log_std_max
        self.body = MLP(in_dim, 2 * act_dim, hidden, activation, layer_norm)

    def distribution_params(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x [*, in] -> mean [*, A], log_std [*, A]."""
        mean, raw = self.body(x).chunk(2, dim=-1)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(raw) + 1.0)
        return mean, log_std

    def forward(
        self,
        x: torch.Tensor,
        generator: torch.Generator | None = None,
        deterministic: bool = False,
        eps: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """x [*, in] -> (action [*, A] in (-1, 1), log_prob [*]).

        Sampling uses the reparameterisation u = mu + sigma * eps with eps drawn from `generator`
        (required unless deterministic or `eps` [*, A] is given: coloured exploration noise,
        samarl.algos.core.exploration); deterministic returns tanh(mu) and its log-density."""
        mean, log_std = self.distribution_params(x)
        std = log_std.exp()
        if deterministic:
            u = mean
        else:
            if eps is None:
                if generator is None:
                    raise ValueError("sampling a TanhGaussianPolicy needs a torch.Generator")
                eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
            u = mean + std * eps
        gauss_log_prob = -0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * math.log(2.0 * math.pi)
        log_det_tanh = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
        log_prob = (gauss_log_prob - log_det_tanh).sum(dim=-1)
        return torch.tanh(u), log_prob
