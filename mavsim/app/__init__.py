"""The composition root: the only part of ``mavsim`` that wires ``mavsim``, ``agents`` and
``transport`` together (the CLI and its commands, the runner, the episode loop, the agent
hosts, the benchmarks, distributed runs, the paper's reproduction)."""
