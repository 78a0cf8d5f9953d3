"""Benchmarks: plain scripts, ``python -m bench.NAME`` each, ``python -m bench`` for all.

Each prints a short markdown table whose figures are ratios against a baseline measured in
the same run (the machines are shared and noisy); none of them is a test.
"""
