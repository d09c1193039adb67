"""The tiny real runs the pipeline tests train, and how they compare run directories."""

# The smallest real sweep: MAPPO (no replay buffer, no warm-up) on 4v2-calm, episodes of 20
# steps, 200 env steps of 2 environments, 2 evaluation episodes.
TINY = dict(
    algos=["mappo"],
    presets=["4v2-calm"],
    seeds=[0, 1],
    steps=200,
    num_envs=2,
    eval_episodes=2,
    scenario_set={"episode.max_steps": 20},
    algo_set={"rollout_length": 10, "ppo_epochs": 2},
    trainer_set={"eval_interval": 0, "checkpoint_interval": 0},
)


def tiny_grid(**changes):
    from samarl.experiments.sweep import load_grid

    return load_grid(**{**TINY, **changes})


def run_files(run_dir):
    """The relative paths of a run directory's files, with TensorBoard's host- and time-stamped
    event file names reduced to their folder."""
    return sorted(
        "tb/<events>"
        if p.parent.name == "tb" and p.name.startswith("events.out.tfevents")
        else str(p.relative_to(run_dir))
        for p in run_dir.rglob("*")
        if p.is_file()
    )
