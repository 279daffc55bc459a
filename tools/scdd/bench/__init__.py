"""Benchmarks: speed against the peers, timing harnesses, operation counts and complexity tables,
the breakdown of a call by function. The C and C++ harnesses are in harness/."""
