"""``shimmy`` and ``python -m shimmy_cli``: the entry point of the command line.

``shimmy --version`` is answered here without importing the command line (typer and the
pydantic it builds its parameters with cost ~0.1 s of start-up); everything else goes to
:func:`shimmy_cli.cli.main`.
"""

import atexit
import gc
import os
import sys


def main() -> None:
    """Console-script entry point: ``shimmy --version`` here, any other command in typer."""
    # a shell-completion request (_SHIMMY_COMPLETE=...) is typer's whatever the arguments
    completing = any(k.endswith("_COMPLETE") for k in os.environ)
    if sys.argv[1:] == ["--version"] and not completing and sys.stdout is not None:
        from shimmy_cli.version import __version__

        try:
            sys.stdout.write(f"shimmy {__version__}\n")
            sys.stdout.flush()
        except BrokenPipeError:  # as typer's click: no traceback, exit 1
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            sys.exit(1)
        return
    # at exit the interpreter's last collection walks every object typer, pydantic and numpy
    # made (~0.13 s of each command); the process frees them anyway: spare it that walk
    atexit.register(gc.freeze)
    # pydantic looks for plugins in every installed distribution's entry points (~10 ms):
    # the command line's validation has none to run, unless the environment says otherwise
    os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
    from shimmy_cli.cli import main as run

    run()


if __name__ == "__main__":  # a spawned worker imports this module too: it must not rerun the CLI
    main()
