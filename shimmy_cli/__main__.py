"""``python -m shimmy_cli`` runs the command-line interface."""

from shimmy_cli.cli import main

if __name__ == "__main__":  # a spawned worker imports this module too: it must not rerun the CLI
    main()
