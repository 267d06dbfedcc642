"""Helpers that several layers share and that import nothing else of crl: the net's
input-size contract (`input_fit`: multiples of 64, resize or pad a pair and bring the
disparity back), `HxW` size text from a command line (`size_text`), the fixed-width
tables the commands print (`text_table`) and the registry behind the layer types and the
datasets (`registry`)."""
