"""Whole-net benchmark (tools/bench_net.py): timing.main, the hand-coded CRL it compares the
prototxt graph with (handcoded_crl), and the profile grouped by kind of op (breakdown)."""
