"""Helpers for tests, benchmarks and the demo: small seeded synthetic logs."""
