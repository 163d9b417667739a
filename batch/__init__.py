"""Batches of fitting jobs: a manifest in, one fit per job, a summary out (docs/batch.md)."""
