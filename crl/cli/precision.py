"""The --bf16 flag of every command that runs the net (crl infer, crl train, crl bench): one
definition, so that one help text says what bfloat16 autocast does and where it is slower."""
# Torch-free: building a parser must not load torch.

BF16_HELP = ("run the convolutions in bfloat16 (torch.autocast; weights and the custom ops stay "
             "float32): faster where the CPU has bfloat16 instructions (AVX-512 BF16, AMX; "
             "docs/benchmarks.md), emulated and slower than float32 elsewhere")


def add_bf16_argument(parser, default_note: str = ""):
    """Add --bf16 (store_true) to `parser`, an ArgumentParser or an argument group (crl train
    puts it in a mutually exclusive group with --fp32); `default_note` is appended to the help
    where a command chooses bfloat16 by itself."""
    help_text = f"{BF16_HELP}. {default_note}" if default_note else BF16_HELP
    return parser.add_argument("--bf16", action="store_true", help=help_text)
