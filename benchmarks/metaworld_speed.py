"""Throughput of the Meta-World suites (16 raw slots per task), one process against two workers:
:mod:`suite_speed` with the Meta-World suites.

    python benchmarks/metaworld_speed.py [--repeats 5] [--iterations 5] [--out results/bench]
"""

from suite_speed import main

if __name__ == "__main__":
    main(suites="mw-reach2,mw-push2,mw-mt10", name="metaworld_speed", slots=16)
