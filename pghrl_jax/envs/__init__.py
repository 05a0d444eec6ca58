"""Environments: pure-JAX ``reset(rng) -> State`` and ``step(state, action) -> State``."""
