"""Coloured exploration noise (`noise_color`): the sequences have unit variance and the spectrum
asked for, white noise is the generator's draws as before, a world's sequence restarts when its
episode ends, every off-policy algorithm explores with it, and a checkpoint continues it."""

import pytest
import torch

from samarl.algos.core.exploration import ActionNoise, powerlaw_noise
from samarl.algos.core.networks import TanhGaussianPolicy
from samarl.algos.core.synthetic import SyntheticEnv
from samarl.algos.registry import make_algorithm
from samarl.env.spec import EXTRAS, EnvSpec

CPU = torch.device("cpu")
SPEC = EnvSpec(n_agents=3, obs_dim=4, state_dim=5, act_dim=2, n_scenes=4, episode_limit=6, extras=tuple(EXTRAS))
OFF_POLICY = ("maddpg", "matd3", "masac", "maac", "dsbm", "samarl_offpolicy")


def _noise(beta, horizon, n=4000, seed=0):
    return powerlaw_noise(beta, horizon, (n,), torch.Generator().manual_seed(seed), CPU)  # [T, n]


@pytest.mark.parametrize("horizon", (400, 401))
@pytest.mark.parametrize("beta", (0.0, 1.0, 2.0))
def test_sequences_have_unit_variance_at_every_step(beta, horizon):
    y = _noise(beta, horizon)
    assert y.shape == (horizon, 4000)
    per_step = y.var(dim=1)  # over 4,000 sequences: each step's variance
    assert abs(per_step.mean().item() - 1.0) < 0.03
    assert per_step.min() > 0.85 and per_step.max() < 1.15  # no step of the sequence louder than the rest
    assert abs(y.mean().item()) < 0.05


@pytest.mark.parametrize("beta", (0.0, 1.0, 2.0))
def test_the_power_spectrum_falls_as_f_to_the_minus_beta(beta):
    y = _noise(beta, 256, n=2000)
    power = torch.fft.rfft(y, dim=0).abs().pow(2).mean(dim=1)  # the mean periodogram
    freqs = torch.fft.rfftfreq(256)
    band = slice(2, 100)  # away from the flattened lowest bins and from Nyquist
    x, z = freqs[band].log(), power[band].log()
    slope = ((x - x.mean()) * (z - z.mean())).sum() / (x - x.mean()).pow(2).sum()
    assert abs(slope.item() + beta) < 0.1


def test_coloured_noise_is_correlated_in_time_and_white_is_not():
    lag1 = {beta: (lambda y: (y[:-1] * y[1:]).mean().item())(_noise(beta, 400)) for beta in (0.0, 1.0, 2.0)}
    assert abs(lag1[0.0]) < 0.02
    assert 0.6 < lag1[1.0] < 0.85 and lag1[2.0] > 0.95


def test_white_noise_is_the_generators_draw_as_before():
    noise = ActionNoise(0.0, 400, torch.Generator().manual_seed(3), CPU)
    reference = torch.Generator().manual_seed(3)
    for _ in range(3):
        assert torch.equal(noise.sample((5, 3, 2)), torch.randn((5, 3, 2), generator=reference))


def test_a_world_whose_episode_ends_starts_a_new_sequence_the_others_go_on():
    noise = ActionNoise(1.0, 10, torch.Generator().manual_seed(0), CPU)
    first = [noise.sample((3, 2, 1)) for _ in range(4)]
    sequences = noise.sequences.clone()
    for t, eps in enumerate(first):  # each world plays its sequence in order
        torch.testing.assert_close(eps, sequences[t])
    noise.episodes_ended(torch.tensor([False, True, False]))
    nxt = noise.sample((3, 2, 1))
    torch.testing.assert_close(nxt[[0, 2]], sequences[4, [0, 2]])
    torch.testing.assert_close(nxt[1], noise.sequences[0, 1])
    assert not torch.equal(noise.sequences[:, 1], sequences[:, 1])
    for _ in range(5):  # worlds 0 and 2 play their sequences to the end of the horizon
        noise.sample((3, 2, 1))
    assert noise.position.tolist() == [10, 6, 10]
    played = noise.sequences.clone()
    after = noise.sample((3, 2, 1))  # and draw afresh at their next step; world 1 goes on
    assert noise.position.tolist() == [1, 7, 1]
    torch.testing.assert_close(after[[0, 2]], noise.sequences[0, [0, 2]])
    assert not torch.equal(noise.sequences[:, [0, 2]], played[:, [0, 2]])
    torch.testing.assert_close(after[1], played[6, 1])


def test_a_batch_of_another_size_starts_every_world_afresh():
    noise = ActionNoise(1.0, 10, torch.Generator().manual_seed(0), CPU)
    noise.sample((3, 2, 1))
    assert noise.sample((5, 2, 1)).shape == (5, 2, 1) and noise.position.tolist() == [1] * 5


def test_the_stochastic_actor_uses_a_given_eps():
    torch.manual_seed(0)
    policy = TanhGaussianPolicy(4, 2, (8,))
    x, eps = torch.randn(6, 4), torch.randn(6, 2)
    mean, log_std = policy.distribution_params(x)
    action, _ = policy(x, None, False, eps)
    torch.testing.assert_close(action, torch.tanh(mean + log_std.exp() * eps))


def _explore(algo, env, before, steps, ended=None):
    ended = [0] if ended is None else ended
    actions = []
    for _ in range(steps):
        a = algo.act(before.obs, before.state, deterministic=False)
        after = env.step(a)
        algo.record(before, a, after)
        if algo.config.noise_color > 0.0:  # a world whose episode ended starts a new sequence
            assert (algo.action_noise.position[after.done] == 0).all()
        ended[0] += int(after.done.sum())
        actions.append(a)
        before = after
    return before, actions


@pytest.mark.parametrize("name", OFF_POLICY)
def test_every_off_policy_algorithm_explores_with_it_and_a_checkpoint_continues_it(name):
    config = {"batch_size": 8, "buffer_size": 200, "hidden": [16], "noise_color": 1.0}
    algo = make_algorithm(name, SPEC, config, seed=0)
    env = SyntheticEnv(SPEC, num_envs=4, seed=0)
    before, _ = _explore(algo, env, env.reset(), 3)
    assert algo.action_noise.sequences is not None and algo.action_noise.sequences.shape[:2] == (6, 4)
    assert algo.action_noise.position.tolist() == [3] * 4
    state = algo.state_dict()
    assert "action_noise" in state
    deterministic = algo.act(before.obs, before.state, deterministic=True)
    assert algo.action_noise.position.tolist() == [3] * 4  # acting greedily draws nothing
    restored = make_algorithm(name, SPEC, config, seed=5)
    restored.load_state_dict(state)
    torch.testing.assert_close(restored.act(before.obs, before.state, deterministic=True), deterministic)
    torch.testing.assert_close(
        restored.act(before.obs, before.state, deterministic=False),
        algo.act(before.obs, before.state, deterministic=False),
    )
    ended = [0]
    _explore(algo, env, before, 12, ended)  # six-step episodes: every world ends one at least
    assert ended[0] >= 4


def test_white_noise_keeps_the_checkpoint_as_it_was():
    algo = make_algorithm("matd3", SPEC, {"batch_size": 8, "buffer_size": 200, "hidden": [16]}, seed=0)
    assert "action_noise" not in algo.state_dict()
