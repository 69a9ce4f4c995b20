"""``python -m shimmy_cli`` runs the command-line interface."""

from shimmy_cli.cli import main

main()
