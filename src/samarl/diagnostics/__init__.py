"""Research tools, apart from the pipeline: the measurements behind docs/sa-marl-offpolicy.md and
docs/tuning.md. Nothing a `samarl` command runs imports them.

- `imitation`: fit an algorithm's actor to the scripted controller, then fine-tune it (does the
  update keep a tracking policy?);
- `critic_probe`: does MATD3's critic rank the scripted action first?;
- `action_gap`: how much one command is worth, Q(s, scripted) - Q(s, other), without a network;
- `tuning`: the learning-rate sweep of the off-policy baselines on simple_spread_v3.

Each runs as `python -m samarl.diagnostics.NAME --help`.
"""
