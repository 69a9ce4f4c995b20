"""``shimmy`` and ``python -m shimmy_cli``: the entry point of the command line.

``shimmy --version`` is answered here without importing the command line (its module and
its imports cost a few ms); everything else goes to :func:`shimmy_cli.cli.main`.
"""

import atexit
import gc
import os
import sys


def main() -> None:
    """Console-script entry point: ``shimmy --version`` here, any other command in cli.main."""
    # a shell-completion request (_SHIMMY_COMPLETE=...) is the command line's, whatever the words
    completing = "_SHIMMY_COMPLETE" in os.environ
    if sys.argv[1:] == ["--version"] and not completing and sys.stdout is not None:
        from shimmy_cli.version import __version__

        try:
            sys.stdout.write(f"shimmy {__version__}\n")
            sys.stdout.flush()
        except BrokenPipeError:  # as the command line: no traceback, exit 1
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            sys.exit(1)
        return
    # at exit the interpreter's last collection walks every object the imports made; the
    # process frees them anyway: spare it that walk
    atexit.register(gc.freeze)
    try:
        from shimmy_cli.cli import main as run
    except KeyboardInterrupt:  # Ctrl-C among the imports: the command line's message and code
        import contextlib

        with contextlib.suppress(AttributeError, OSError, ValueError):  # stderr closed
            sys.stderr.write("error: interrupted; nothing was written\n")
        exec("pass")  # see cli.main: an interrupt out of an import's exec'd string marks the exit
        sys.exit(130)
    run()


if __name__ == "__main__":  # a spawned worker imports this module too: it must not rerun the CLI
    main()
