"""A tiny real sweep: two algorithms x two presets x two seeds, trained for a few hundred
environment steps, each finished with its final evaluation (samarl.experiments.final_eval), and
the scripted and random references on 4v2-calm."""

from pathlib import Path

ALGORITHMS = {
    # small batch and buffer, a short warm-up: updates run within the few hundred steps
    "maddpg": (
        {"batch_size": 32, "buffer_size": 1_000, "hidden": [32, 32]},
        {"warmup_steps": 40, "updates_per_step": 0.25},
    ),
    "mappo": ({"rollout_length": 10, "ppo_epochs": 2, "hidden": [32, 32]}, {}),
}
PRESETS = ("4v2-calm", "4v2-interfered")
SEEDS = (0, 1)
ENV_STEPS = 160  # 2 envs x 20-step episodes: 8 training episodes per seed
EVAL_EPISODES = 2
SCENARIO = {"episode.max_steps": 20}


def build_sweep(root: Path) -> Path:
    """Train every algorithm x preset x seed into root/ALGO/PRESET/seedS and evaluate it; the
    references go to root/_reference/POLICY/4v2-calm."""
    from samarl.env.factory import resolve_config
    from samarl.experiments.final_eval import evaluate_baseline, evaluate_run
    from samarl.experiments.train import train

    for algo, (algo_overrides, trainer_overrides) in ALGORITHMS.items():
        for preset in PRESETS:
            for seed in SEEDS:
                run_dir = root / algo / preset / f"seed{seed}"
                train(
                    algo,
                    preset,
                    seed=seed,
                    run_dir=run_dir,
                    total_env_steps=ENV_STEPS,
                    num_envs=2,
                    eval_episodes=EVAL_EPISODES,
                    scenario_overrides=SCENARIO,
                    algo_overrides=algo_overrides,
                    trainer_overrides={"eval_interval": 0, "checkpoint_interval": 0, **trainer_overrides},
                    progress=False,
                )
                evaluate_run(run_dir, episodes=EVAL_EPISODES, progress=False)
    for policy in ("scripted", "random"):
        evaluate_baseline(
            policy,
            root / "_reference" / policy / "4v2-calm",
            resolve_config("4v2-calm", SCENARIO),
            episodes=EVAL_EPISODES,
            progress=False,
        )
    return root
