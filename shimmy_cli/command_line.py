"""The command line's grammar: options and arguments declared on the command functions,
parsed into their keyword arguments, the help texts, and shell completion.

:mod:`shimmy_cli.cli` declares each command as a function whose parameters are annotated
with an :class:`Option` or :class:`Argument` (``Annotated[int | None, Option("--workers",
min=1, help=...)] = None``): the parameter's type, default and help are the command line's.
It imports the standard library and :mod:`shimmy_cli.io.messages` alone, so a command
starts fast.
"""

from __future__ import annotations

import os
import sys
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shimmy_cli.io.messages import did_you_mean, printable

__all__ = [
    "COMMANDS",
    "PROGRAM",
    "ROOT_OPTIONS",
    "SHELLS",
    "Argument",
    "Option",
    "Parameter",
    "RootRequest",
    "UsageError",
    "answer_completion",
    "command",
    "command_help",
    "completion_script",
    "completions",
    "echo",
    "install_completion",
    "parameters",
    "parse",
    "parse_root",
    "printable",
    "root_help",
]  # fmt: skip

PROGRAM = "shimmy"
SUMMARY = "Predict landing-gear wheel shimmy: critical speeds and limit-cycle amplitudes."


def echo(message: str, err: bool = False) -> None:
    """``message`` and a newline on stdout (or stderr, its control characters escaped, and
    nothing said where stderr cannot be written), flushed."""
    if not err:
        sys.stdout.write(f"{message}\n")
        sys.stdout.flush()
        return
    try:
        sys.stderr.write(f"{printable(message)}\n")
        sys.stderr.flush()
    except (OSError, ValueError):  # stderr closed or full: the exit code still tells
        pass


class Option:
    """A command's option: its flags (``-o``, ``--output``), help text, for an integer the
    least value it takes, and the values completion offers (``choices``; the command checks
    what it is given). Its type and default are the command function's parameter's."""

    __slots__ = ("choices", "flags", "help", "min")

    def __init__(
        self, *flags: str, help: str, min: int | None = None, choices: tuple[str, ...] = ()
    ) -> None:
        self.flags, self.help, self.min, self.choices = flags, help, min, choices


@dataclass(frozen=True)
class Argument:
    """A command's positional argument, its help text and the values completion offers."""

    help: str
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class Parameter:
    """One parameter of a command as the parser reads it."""

    name: str
    kind: type  # str, int, float, Path or bool (a flag)
    default: Any
    spec: Option | Argument
    required: bool

    @property
    def label(self) -> str:
        """How messages name it: its long flag, or the argument's name."""
        if isinstance(self.spec, Option):
            return max(self.spec.flags, key=len)
        return self.name


#: The commands, in the order ``shimmy --help`` lists them: name -> function.
COMMANDS: dict[str, Callable[..., None]] = {}


def command(name: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Register a command: its parameters are read from its annotations when it is run."""

    def register(fn: Callable[..., None]) -> Callable[..., None]:
        COMMANDS[name] = fn
        return fn

    return register


def parameters(fn: Callable[..., None]) -> list[Parameter]:
    """A command function's parameters: each one's type, default and Option or Argument."""
    hints = typing.get_type_hints(fn, include_extras=True)
    code = fn.__code__
    names = code.co_varnames[: code.co_argcount]
    given = fn.__defaults__ or ()
    defaults = dict(zip(names[len(names) - len(given) :], given, strict=True))
    found = []
    for name in names:
        annotated = hints[name]
        base, spec = typing.get_args(annotated)[:2]
        kinds = [t for t in (typing.get_args(base) or (base,)) if t is not type(None)]
        required = name not in defaults
        found.append(Parameter(name, kinds[0], defaults.get(name), spec, required))
    return found


class UsageError(ValueError):
    """A command line that names no command, an unknown option, a bad option value."""

    def __init__(self, message: str, command: str | None = None, show_help: bool = False) -> None:
        super().__init__(message)
        self.command, self.show_help = command, show_help


def _converted(param: Parameter, text: str, command: str) -> Any:
    """``text`` as the parameter's type (an integer may be written 2.0, as before)."""
    flag = param.label
    if param.kind is int:
        try:
            number = float(text)
            value = int(number) if number.is_integer() else None
        except (ValueError, OverflowError):
            value = None
        if value is None:
            message = f"Invalid value for '{flag}': {text!r} is not a valid integer"
            raise UsageError(message, command)
        if param.spec.min is not None and value < param.spec.min:
            raise UsageError(
                f"Invalid value for '{flag}': Input should be greater than or equal to "
                f"{param.spec.min}, got {value}",
                command,
            )
        return value
    if param.kind is float:
        try:
            return float(text)
        except ValueError:
            message = f"Invalid value for '{flag}': {text!r} is not a valid number"
            raise UsageError(message, command) from None
    return Path(text) if param.kind is Path else text


def parse(name: str, args: list[str]) -> dict[str, Any] | None:
    """The keyword arguments of command ``name`` from ``args``; None after printing its help.

    Options may come before, between and after the arguments; ``--opt=value`` and
    ``--opt value`` are the same; an option given twice keeps its last value; after ``--``
    every word is an argument. Long options are never abbreviated.

    Raises
    ------
    UsageError
        An unknown option, a missing value or argument, a value of the wrong type.
    """
    params = parameters(COMMANDS[name])
    flags = {f: p for p in params if isinstance(p.spec, Option) for f in p.spec.flags}
    positional = [p for p in params if isinstance(p.spec, Argument)]
    options = args[: args.index("--")] if "--" in args else args
    if "--help" in options or "-h" in options:  # help first, whatever else is wrong
        echo(command_help(name))
        return None
    values: dict[str, Any] = {}
    words: list[str] = []
    items = list(args)
    while items:
        word = items.pop(0)
        if word == "--":
            words.extend(items)
            break
        if not word.startswith("-") or word == "-" or _is_number(word):
            words.append(word)
            continue
        if word.startswith("--"):
            flag, eq, attached = word.partition("=")
        elif len(word) > 2 and word[:2] in flags:  # -qo x as -q -o x, -ox.toml as -o x.toml
            flag, eq, attached = word[:2], "", ""
            if flags[flag].kind is not bool:
                eq, attached = "=", word[2:]
            else:
                items.insert(0, "-" + word[2:])
        else:
            flag, eq, attached = word, "", ""
        param = flags.get(flag)
        if param is None:
            hint = did_you_mean(flag, [*flags, "--help"])
            raise UsageError(f"No such option: {flag}{hint}", name)
        if param.kind is bool:
            if eq:
                raise UsageError(f"Option '{flag}' does not take a value", name)
            values[param.name] = True
            continue
        if eq:
            text = attached
        elif items:
            text = items.pop(0)
        else:
            raise UsageError(f"Option '{flag}' requires an argument", name)
        values[param.name] = _converted(param, text, name)
    if len(words) > len(positional):
        extra = " ".join(words[len(positional) :])
        raise UsageError(f"Got unexpected extra arguments ({extra})", name)
    for param, word in zip(positional, words, strict=False):
        values[param.name] = _converted(param, word, name)
    for param in params:
        if param.name not in values:
            if param.required:
                what = "option" if isinstance(param.spec, Option) else "argument"
                raise UsageError(f"Missing {what} '{param.label}'", name)
            values[param.name] = param.default
    return values


def _is_number(word: str) -> bool:
    """``-3`` is a value (a negative number), not an option."""
    try:
        float(word)
    except ValueError:
        return False
    return True


def _paragraphs(text: str) -> list[str]:
    return [" ".join(p.split()) for p in (text or "").strip().split("\n\n") if p.strip()]


def _columns(rows: list[tuple[str, str]], width: int) -> list[str]:
    import textwrap

    left = min(max((len(a) for a, _ in rows), default=0) + 2, 30)
    lines = []
    for a, b in rows:
        wrapped = textwrap.wrap(b, max(width - left - 2, 20)) or [""]
        if len(a) + 2 > left:
            lines.append(f"  {a}")
            lines.extend(" " * (left + 2) + w for w in wrapped)
        else:
            lines.append(f"  {a.ljust(left)}{wrapped[0]}")
            lines.extend(" " * (left + 2) + w for w in wrapped[1:])
    return lines


def _width() -> int:
    import shutil

    return max(min(shutil.get_terminal_size((100, 24)).columns, 120), 60)


def command_help(name: str) -> str:
    """``shimmy NAME --help``: usage, the command's doc, its arguments and options."""
    import textwrap

    fn = COMMANDS[name]
    width = _width()
    params = parameters(fn)
    args = [p for p in params if isinstance(p.spec, Argument)]
    usage = " ".join(p.name.upper() if p.required else f"[{p.name.upper()}]" for p in args)
    lines = [f"Usage: {PROGRAM} {name} [OPTIONS] {usage}".rstrip(), ""]
    for paragraph in _paragraphs(fn.__doc__ or ""):
        lines += [*textwrap.wrap(paragraph, width - 2, initial_indent="  ",
                                 subsequent_indent="  "), ""]  # fmt: skip
    if args:
        rows = [(p.name.upper(), p.spec.help + (" [required]" if p.required else
                 f" [default: {p.default}]")) for p in args]  # fmt: skip
        lines += ["Arguments:", *_columns(rows, width), ""]
    rows = []
    for p in params:
        if isinstance(p.spec, Option):
            value = "" if p.kind is bool else f" {_metavar(p)}"
            shown = p.default is not None and p.kind is not bool
            extra = f" [default: {p.default}]" if shown else (" [required]" if p.required else "")
            if p.spec.min is not None:
                extra += f" [>= {p.spec.min}]"
            shown_flags = sorted(p.spec.flags, key=len)  # -o, --output
            rows.append((", ".join(shown_flags) + value, p.spec.help + extra))
    rows.append(("-h, --help", "Show this message and exit."))
    lines += ["Options:", *_columns(rows, width)]
    return "\n".join(lines)


def _metavar(param: Parameter) -> str:
    return {int: "INTEGER", float: "NUMBER", Path: "PATH"}.get(param.kind, "TEXT")


def root_help() -> str:
    """``shimmy --help``: the commands, each with the first sentence of its doc."""
    width = _width()
    rows = [
        ("--version", "Print the version."),
        ("--debug", "Show tracebacks of errors."),
        ("--install-completion [SHELL]", "Install completion for bash, zsh or fish (default: "
         "the current shell)."),
        ("--show-completion [SHELL]", "Show the completion script, to copy it or customize the "
         "installation."),
        ("-h, --help", "Show this message and exit."),
    ]  # fmt: skip
    commands = []
    for name, fn in COMMANDS.items():
        first = _paragraphs(fn.__doc__ or "")[0] if fn.__doc__ else ""
        commands.append((name, first.split(". ")[0].rstrip(".") + "."))
    return "\n".join(
        [f"Usage: {PROGRAM} [OPTIONS] COMMAND [ARGS]...", "", f"  {SUMMARY}", "",
         "Options:", *_columns(rows, width), "", "Commands:", *_columns(commands, width)]
    )  # fmt: skip


# --------------------------------------------------------------------------- completion

SHELLS = ("bash", "zsh", "fish")
_BASH = """_shimmy_completion() {
    local IFS=$'\\n'
    COMPREPLY=( $(env COMP_WORDS="${COMP_WORDS[*]}" COMP_CWORD=$COMP_CWORD \\
                  _SHIMMY_COMPLETE=complete_bash shimmy) )
    return 0
}
complete -o default -F _shimmy_completion shimmy
"""
_SCRIPTS = {
    "bash": _BASH,
    # bashcompinit needs compinit's compdef, which a plain ~/.zshrc may not have loaded
    "zsh": "(( $+functions[compdef] )) || { autoload -Uz compinit && compinit }\n"
    "autoload -Uz bashcompinit && bashcompinit\n" + _BASH,
    "fish": """function __shimmy_complete
    set -l words (commandline -opc) (commandline -ct)
    env COMP_WORDS=(string join \\n -- $words | string collect) \\
        COMP_CWORD=(math (count $words) - 1) _SHIMMY_COMPLETE=complete_fish shimmy
end
complete -c shimmy -a '(__shimmy_complete)'
""",
}
ROOT_OPTIONS = ("--version", "--debug", "--install-completion", "--show-completion", "--help")


def completions(words: list[str], index: int) -> list[str]:
    """What completes word ``index`` of ``words`` (``shimmy`` first): a command, an option, or
    the ``choices`` of an option's value or an argument; nothing where a file name goes (the
    shell offers files then). An index past the words is the next word's."""
    index = max(0, min(index, len(words)))  # a shell's (or a hand's) index out of range
    current = words[index] if index < len(words) else ""
    # the command is the first word after the root options
    at = next((i for i in range(1, min(index, len(words))) if not words[i].startswith("-")), None)
    if at is None:
        offered = [*COMMANDS, *ROOT_OPTIONS] if current.startswith("-") else list(COMMANDS)
        return [w for w in offered if w.startswith(current)]
    name = words[at]
    if name not in COMMANDS:
        return []
    params = parameters(COMMANDS[name])
    valued = {f: p for p in params if isinstance(p.spec, Option) and p.kind is not bool
              for f in p.spec.flags}  # fmt: skip
    previous = words[index - 1]
    if previous in valued:
        return [c for c in valued[previous].spec.choices if c.startswith(current)]
    if current.startswith("-"):
        flags = [f for p in params if isinstance(p.spec, Option) for f in p.spec.flags]
        return [f for f in [*flags, "--help"] if f.startswith(current)]
    # the next argument's choices (the arguments given so far: words that are no option's)
    given = [w for i, w in enumerate(words[at + 1 : index], at + 1)
             if not w.startswith("-") and words[i - 1] not in valued]  # fmt: skip
    arguments = [p for p in params if isinstance(p.spec, Argument)]
    if len(given) < len(arguments):
        return [c for c in arguments[len(given)].spec.choices if c.startswith(current)]
    return []


def answer_completion() -> None:
    """Print the completions the shell asks for: ``COMP_WORDS`` (the words, one a line, as
    the scripts send them; or separated by spaces) and ``COMP_CWORD`` (the word's index)."""
    text = os.environ.get("COMP_WORDS", "")
    words = text.split("\n") if "\n" in text else text.split()
    try:
        index = int(os.environ.get("COMP_CWORD", len(words)))
    except ValueError:
        index = len(words)
    echo("\n".join(completions(words, index)))


def completion_script(name: str | None) -> tuple[str, str]:
    """The shell ``name`` (default: ``$SHELL``'s) and its completion script."""
    shell = _shell(name)
    return shell, _SCRIPTS[shell]


def _shell(name: str | None) -> str:
    shell = name or Path(os.environ.get("SHELL", "bash")).name
    if shell not in SHELLS:
        raise UsageError(f"completion for {shell!r}: expected one of {', '.join(SHELLS)}")
    return shell


@dataclass(frozen=True)
class RootRequest:
    """What the words before a command ask for: at most one of version, help and a
    completion action (``("show" | "install", shell or None)``), else ``command`` and its
    ``words``; ``debug`` with any of them."""

    debug: bool = False
    version: bool = False
    help: bool = False
    completion: tuple[str, str | None] | None = None
    command: str = ""
    words: tuple[str, ...] = ()


def parse_root(args: list[str]) -> RootRequest:
    """The root options and the command named after them.

    Raises
    ------
    UsageError
        An unknown root option, no command, or an unknown one (with the nearest name).
    """
    items, debug = list(args), False
    while items and items[0].startswith("-"):
        word = items.pop(0)
        if word == "--debug":
            debug = True
        elif word == "--version":
            return RootRequest(debug=debug, version=True)
        elif word in ("--help", "-h"):
            return RootRequest(debug=debug, help=True)
        elif word in ("--show-completion", "--install-completion"):
            shell = items.pop(0) if items and not items[0].startswith("-") else None
            action = "show" if word == "--show-completion" else "install"
            return RootRequest(debug=debug, completion=(action, shell))
        else:
            raise UsageError(f"No such option: {word}{did_you_mean(word, list(ROOT_OPTIONS))}")
    if not items:
        raise UsageError("Missing command: give one of " + ", ".join(COMMANDS), show_help=True)
    name = items.pop(0)
    if name not in COMMANDS:
        raise UsageError(f"No such command {name!r}{did_you_mean(name, list(COMMANDS))}")
    return RootRequest(debug=debug, command=name, words=tuple(items))


def install_completion(name: str | None) -> Path:
    """Write shell ``name``'s (default: ``$SHELL``'s) completion script and source it from
    the shell's start-up file; the file that now loads it."""
    shell, content = completion_script(name)
    home = Path.home()
    if shell == "fish":
        target = home / ".config" / "fish" / "completions" / "shimmy.fish"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(content, encoding="utf-8")
        return target
    script = home / f".shimmy-complete.{shell}"
    script.write_text(content, encoding="utf-8")
    rc = home / (".bashrc" if shell == "bash" else ".zshrc")
    line = f"source {script}"
    text = rc.read_text(encoding="utf-8") if rc.exists() else ""
    if line not in text.splitlines():
        with open(rc, "a", encoding="utf-8") as fh:
            fh.write(("" if not text or text.endswith("\n") else "\n") + line + "\n")
    return rc
