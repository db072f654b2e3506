"""Benchmarks of refit3d: ``python -m benchmarks NAME [options]``; never part of the tests."""
