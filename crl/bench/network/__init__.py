"""Whole-net benchmarks: `crl bench net` (timing.run), the hand-coded CRL it compares the
prototxt graph with (handcoded_crl) and the profile grouped by kind of op (breakdown);
`crl bench inference` (inference.run), its modes, side-by-side table and size sweep."""
