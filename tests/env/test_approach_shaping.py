"""The approach shaping inside the environment: it is the discounted change of the potential of
the distances the step reports, it is part of the scene reward, and it can be switched off."""

import torch

import samarl
from samarl.env.scripted import ScriptedController


def _two_steps(overrides=None):
    env = samarl.make_env("4v2-calm", num_envs=3, seed=4, overrides=overrides)
    result = env.reset()
    ctl = ScriptedController.for_env(env)
    first = env.step(ctl(result.obs))
    second = env.step(ctl(first.obs))
    return env, first, second


def test_approach_is_gamma_phi_next_minus_phi_of_the_reported_distances():
    env, first, second = _two_steps()
    cfg = env.cfg.reward
    off = lambda r: (r.info["dist_to_target"] - cfg.d_target_m).abs()  # noqa: E731
    expected = cfg.approach_gamma * (-off(second) / cfg.approach_scale_m) + off(first) / cfg.approach_scale_m
    assert torch.allclose(second.info["reward_components"]["approach"], expected, atol=1e-5)
    c = second.info["reward_components"]
    scene = cfg.w_track * c["track"] + cfg.w_vel * c["vel"] + cfg.w_approach * c["approach"]
    assert torch.allclose(second.extras["reward_scene"], scene, atol=1e-6)


def test_slot_potential_reads_the_distance_to_the_ring_slot_and_zero_weight_turns_it_off():
    env, first, second = _two_steps({"reward.approach_to": "slot"})
    slot = env.scenario.approach_distance(env)
    ring = (env.scenario.dist_to_target(env) - env.cfg.reward.d_target_m).abs()
    assert torch.all(slot >= ring - 1e-4)  # a slot is on the ring
    _, _, off = _two_steps({"reward.w_approach": 0.0})
    _, _, on = _two_steps()
    assert torch.allclose(
        off.extras["reward_scene"] + on.info["reward_components"]["approach"], on.extras["reward_scene"], atol=1e-5
    )
