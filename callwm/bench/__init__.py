"""Throughput benchmarks run by ``callwm bench TARGET`` (one module per target)."""
