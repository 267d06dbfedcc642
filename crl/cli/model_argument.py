"""The --checkpoint flag of every command that runs a model: one definition, `default` naming
the shipped model; crl.models.resolve_model turns its value into the file."""
# Torch-free: building a parser must not load torch.

from crl.models import DEFAULT_NAME


def add_checkpoint_argument(parser, what: str = "model file"):
    """Add --checkpoint MODEL to `parser`: `what` (a model file, or what else the command
    reads), or `default` for the shipped model, which is also used when the flag is left out."""
    return parser.add_argument("--checkpoint", metavar="MODEL",
                               help=f"{what}, or '{DEFAULT_NAME}' for the shipped model (the default)")
