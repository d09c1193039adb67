"""The loop the algorithm tests share: step an environment with an algorithm's stochastic policy."""


def collect(algo, env, steps, before=None):
    """`steps` batched steps of `env` acted by `algo` (deterministic=False) and recorded by it, from
    `before` (default: a fresh reset). Returns the last step's result."""
    before = env.reset() if before is None else before
    for _ in range(steps):
        actions = algo.act(before.obs, before.state, deterministic=False)
        after = env.step(actions)
        algo.record(before, actions, after)
        before = after
    return before
