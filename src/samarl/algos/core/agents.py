"""Tensor helpers for N agents handled together (no Python loop over agents anywhere).

Parameter-shared networks evaluate all agents as rows of one batch [B, N, D]; these helpers
build those rows.
"""

from __future__ import annotations

import dataclasses

import torch


def append_agent_id(x: torch.Tensor) -> torch.Tensor:
    """x [..., N, D] -> [..., N, D + N]: agent i's row gets the one-hot e_i appended.

    Parameter-shared actors and critics use it to tell agents apart (the usual remedy for shared
    parameters in MARL; Gupta et al. 2017, Terry et al. 2020 "Revisiting parameter sharing")."""
    n = x.shape[-2]
    eye = torch.eye(n, dtype=x.dtype, device=x.device).expand(*x.shape[:-1], n)
    return torch.cat([x, eye], dim=-1)


def joint_actions(actions: torch.Tensor) -> torch.Tensor:
    """actions [B, N, A] -> [B, N, N*A]: every agent's row holds the joint action (a_1, ..., a_N)."""
    b, n, a = actions.shape
    return actions.reshape(b, 1, n * a).expand(b, n, n * a)


def joint_actions_with_own(actions: torch.Tensor, own: torch.Tensor) -> torch.Tensor:
    """actions [B, N, A] (e.g. from the buffer), own [B, N, A] (e.g. the current policy's) ->
    [B, N, N*A] where row i is (a_1, ..., own_i, ..., a_N): the joint action of MADDPG's policy
    gradient for agent i, Q_i(s, a_1, ..., mu_i(o_i), ..., a_N) (Lowe et al. 2017, §4.1)."""
    b, n, a = actions.shape
    eye = torch.eye(n, dtype=torch.bool, device=actions.device)[None, :, :, None]  # [1, N(i), N(j), 1]
    rows = torch.where(eye, own[:, None, :, :], actions[:, None, :, :])  # [B, N(i), N(j), A]
    return rows.reshape(b, n, n * a)


def centralised_critic_input(state: torch.Tensor, joint: torch.Tensor) -> torch.Tensor:
    """state [B, S], joint [B, N, N*A] -> [B, N, S + N*A + N]: agent i's critic input
    (global state, joint action, one-hot i) for a parameter-shared centralised critic."""
    b, n, _ = joint.shape
    return append_agent_id(torch.cat([state[:, None, :].expand(b, n, state.shape[-1]), joint], dim=-1))


@dataclasses.dataclass(frozen=True)
class AgentInputs:
    """Every agent's input row [shared, own_i], held factored: `shared` [*, S] once per world (the
    global state), `own` [*, N, D] per agent (its observation, its one-hot id).

    A centralised critic reads [x, o_i, e_i] for every agent i; concatenated, the state x is
    repeated N times (at 12v4 and 1024 worlds x 32 steps, 0.7 GB of which 84 % is copies of x). A
    network's first layer takes the factored form (`MLP.forward_agents`: W [x, o_i] = W_x x + W_o o_i,
    the product with x computed once per world). Indexing selects worlds: inputs[rows]."""

    shared: torch.Tensor
    own: torch.Tensor

    def __getitem__(self, index) -> "AgentInputs":
        return AgentInputs(self.shared[index], self.own[index])

    def flatten(self, start: int, end: int) -> "AgentInputs":
        """Merge the leading (world) axes start..end of both parts, as Tensor.flatten does."""
        return AgentInputs(self.shared.flatten(start, end), self.own.flatten(start, end))

    def concatenated(self) -> torch.Tensor:
        """The rows spelled out: [*, N, S + D]."""
        n = self.own.shape[-2]
        shared = self.shared.unsqueeze(-2).expand(*self.shared.shape[:-1], n, self.shared.shape[-1])
        return torch.cat([shared, self.own], dim=-1)

    @property
    def dim(self) -> int:
        """S + D, the width of one concatenated row."""
        return self.shared.shape[-1] + self.own.shape[-1]
