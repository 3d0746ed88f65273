"""Distributed runs: the env in one process, the agents in workers, zenoh in between.

A composition root (like mavsim/app/runner.py): it wires mavsim, agents and transport. See
docs/DISTRIBUTED.md.
"""
