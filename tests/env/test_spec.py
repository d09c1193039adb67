"""The generic contract: the extras an environment declares, their checks, and the forms older
checkpoints and run files hold them in."""

import pytest
import torch

from samarl.env.spec import EXTRAS, EnvSpec, StepResult, extras_for
from samarl.experiments.runs import run_spec

SIZES = dict(n_agents=3, obs_dim=4, state_dim=5, act_dim=2, episode_limit=6)


def test_a_spec_refuses_an_unknown_extra_by_name_and_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown \['heading'\]; allowed: reward_scene"):
        EnvSpec(**SIZES, n_scenes=0, extras=("heading",))


@pytest.mark.parametrize("n_scenes, extras", [(4, ()), (0, ("scene",))])
def test_scene_labels_come_exactly_with_a_task_that_has_scenes(n_scenes, extras):
    with pytest.raises(ValueError, match="n_scenes"):
        EnvSpec(**SIZES, n_scenes=n_scenes, extras=extras)


def test_extras_from_a_json_list_become_a_tuple():
    spec = EnvSpec(**SIZES, n_scenes=0, extras=["topology"])
    assert spec.extras == ("topology",) and hash(spec)


def test_an_algorithm_keeps_what_it_needs_and_what_it_reads_where_given():
    spec = EnvSpec(**SIZES, n_scenes=0, extras=("reward_scene", "reward_general", "reception"))
    kept = extras_for(spec, ("reward_scene", "reward_general"), ("scene", "topology", "reception"), "x")
    assert kept == ("reward_scene", "reward_general", "reception")
    with pytest.raises(ValueError, match="x needs the environment's extras topology"):
        extras_for(spec, ("topology",), (), "x")


def test_a_result_from_an_old_checkpoint_moves_the_named_fields_into_extras():
    b, n = 2, 3
    old = {
        "obs": torch.zeros(b, n, 4),
        "state": torch.zeros(b, 5),
        "reward": torch.ones(b, n),
        "reward_scene": torch.full((b, n), 0.25),
        "reward_general": torch.full((b, n), 0.75),
        "scene": torch.zeros(b, n, dtype=torch.long),
        "terminated": torch.zeros(b, dtype=torch.bool),
        "truncated": torch.zeros(b, dtype=torch.bool),
        "topology": torch.ones(b, n, n, dtype=torch.bool),
        "reception": torch.ones(b, n, dtype=torch.bool),
        "final_obs": None,
        "final_state": None,
        "info": {},
    }
    result = StepResult.from_fields(old)
    assert set(result.extras) == set(EXTRAS)
    assert torch.equal(result.extras["reward_scene"], old["reward_scene"])
    new = StepResult.from_fields(
        {k: getattr(result, k) for k in ("obs", "state", "reward", "extras", "info")}
        | {
            "terminated": result.terminated,
            "truncated": result.truncated,
        }
    )
    assert new.extras.keys() == result.extras.keys()


@pytest.mark.parametrize("n_scenes", [4, 0])
def test_a_run_file_without_extras_gets_those_every_environment_gave_before_they_were_named(n_scenes):
    spec = run_spec({"env_spec": {**SIZES, "n_scenes": n_scenes}})
    expected = set(EXTRAS) - ({"scene"} if n_scenes == 0 else set())
    assert set(spec.extras) == expected
    assert run_spec({"env_spec": {**SIZES, "n_scenes": 0, "extras": ["reward_scene"]}}).extras == ("reward_scene",)
