"""``python -m admbench`` (and ``torchrun -m admbench``) runs the CLI."""

from admbench.cli import main

main()
