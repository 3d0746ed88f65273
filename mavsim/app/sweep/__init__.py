"""``mavsim sweep``: a user-defined grid of episodes (seeds x policies x ``--set`` axes) on an
engine (``mavsim.app.engines``), resumable, into one tidy results table and a summary with
paired CIs per policy.

Modules: ``grid`` (parse the axes, one cell per episode, its config hash), ``task`` (what a
worker runs for one cell), ``store`` (the append-only cell log, the results table),
``summary`` (per-policy CIs and paired differences), ``command`` (the typer command).
"""
