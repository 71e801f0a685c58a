"""Experiments: recipes (SPEC section 6), the resumable multi-seed runner, and reports."""
