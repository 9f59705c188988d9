"""``laserbench``: the Typer app assembled from one module per command, its error handling and
the entry point :func:`main`.

User mistakes end as one line on stderr (``laserbench: error: ...``) and exit code 2: every
:class:`bench.errors.UserInputError` raised by a command, and the usage errors Typer finds while
parsing. A full disk or a read-only folder is one line and exit 2 too; anything else is a bench bug:
one line naming it and exit 1 (``LASERBENCH_DEBUG=1`` shows the traceback). Ctrl-C ends with one
line and exit 130; nothing is left half-written because every file is written to a temporary name
and renamed.

This module imports only the standard library at the top, so :func:`main` can take Ctrl-C over
before typer and the command modules are imported; importing it (or any ``bench.cli`` module)
leaves the interpreter's SIGINT handler alone. Mitsuba, numpy and the pipeline are imported
inside the commands that need them.
"""

from __future__ import annotations

import functools
import gc
import os
import signal
import sys

#: The command modules in the order of ``laserbench --help``; each has a ``typer.Typer`` named
#: ``app``: a top-level command's (merged into laserbench) or a command group's (its ``name``).
COMMAND_MODULES = (
    "render",
    "extractors",
    "run",
    "extract",
    "experiment",
    "scan",
    "report",
    "design",
    "calibrate",
    "sweep",
    "perf",
    "regression",
    "cache",
)

#: User-input errors that do not subclass UserInputError (yet): (module, class). Looked up in
#: ``sys.modules`` only, so an error whose module was never imported costs no import.
_OTHER_USER_ERRORS = (
    ("bench.render.mitsuba_env", "BackendError"),  # no usable Mitsuba/LLVM: the machine's, exit 2
    ("bench.pipeline.jobs.scan", "ScanError"),
    ("bench.pipeline.jobs.extract", "ExtractInputError"),
)

#: errno values that mean the machine or the user's folders, not the bench: a full disk, a
#: read-only or foreign folder, a folder where a file should go.
_ENVIRONMENT_ERRNOS = (
    "ENOSPC",
    "EDQUOT",
    "EROFS",
    "EACCES",
    "EPERM",
    "EISDIR",
    "ENOTDIR",
    "EFBIG",
    "ENAMETOOLONG",
)

#: Options whose value is a folder: an empty value is a mistake, never "the current folder".
_PATH_OPTIONS = ("--out", "--cache")

_INTERRUPTED = "interrupted; outputs written so far are complete files"

_failed: list[str] = []  # messages already printed this run (an interrupt is not printed twice)


def fail(message: str, code: int = 2):  # 2: bench.errors.USER_ERROR_EXIT
    """Print ``laserbench: error: MESSAGE`` on stderr and end the command with ``code``."""
    import typer

    typer.echo(f"laserbench: error: {message}", err=True)
    _failed.append(message)
    raise typer.Exit(code)


def is_user_error(exc: BaseException) -> bool:
    """True for a mistake in the user's input (printed as one line, exit 2)."""
    from bench.errors import UserInputError

    if isinstance(exc, UserInputError):
        return True
    for module, name in _OTHER_USER_ERRORS:
        cls = getattr(sys.modules.get(module), name, None)
        if cls is not None and isinstance(exc, cls):
            return True
    return False


def guard(func):
    """Turn what a command raises into one line on stderr and the exit code (see the module)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        import typer

        from bench import settings
        from bench.errors import INTERNAL_ERROR_EXIT, INTERRUPTED_EXIT, one_line

        try:
            return func(*args, **kwargs)
        except KeyboardInterrupt:
            fail(_INTERRUPTED, code=INTERRUPTED_EXIT)
        except (typer.Exit, typer.Abort, _usage_error()):
            raise  # main's to print (a usage error raised by a command: typer.BadParameter)
        except Exception as exc:
            if is_user_error(exc):
                if settings.debug():  # e.g. the traceback inside a user's scene
                    import traceback

                    traceback.print_exception(exc, file=sys.stderr)
                fail(str(exc))  # not one_line: it strips the "--" of "--frames must be > 0"
            if interrupted(exc):  # Ctrl-C inside an extension's import (Mitsuba) arrives wrapped
                fail(_INTERRUPTED, code=INTERRUPTED_EXIT)
            environment = environment_error(exc)
            if environment:
                fail(environment)
            if settings.debug():
                raise
            fail(
                f"internal error: {type(exc).__name__}: {one_line(str(exc))} "
                "(LASERBENCH_DEBUG=1 shows the traceback)",
                code=INTERNAL_ERROR_EXIT,
            )

    wrapper.__laserbench_guarded__ = True
    return wrapper


def _usage_error() -> type:
    """Click's UsageError as typer uses it (typer vendors click): BadParameter's base class."""
    import typer

    return next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")


def interrupted(exc: BaseException) -> bool:
    """True when a KeyboardInterrupt is anywhere in the exception's cause/context chain."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def environment_error(exc: BaseException) -> str:
    """One line for an OSError caused by the environment (exit 2), "" for anything else."""
    import errno

    if not isinstance(exc, OSError) or exc.errno is None:
        return ""
    if errno.errorcode.get(exc.errno) not in _ENVIRONMENT_ERRNOS:
        return ""
    # A rename names its temporary file first and the target second: the user wants the target.
    target = exc.filename2 or exc.filename
    where = f"{target}: " if target else ""
    return f"cannot write {where}{exc.strerror or exc}"


def _guard_commands(group) -> None:
    """Wrap every command (and a group's callback) of the Typer ``group`` in :func:`guard`."""
    infos = [*group.registered_commands]
    if group.registered_callback is not None:
        infos.append(group.registered_callback)
    for info in infos:
        if info.callback is not None and not getattr(info.callback, "__laserbench_guarded__", False):
            info.callback = guard(info.callback)


@functools.cache
def build_app():
    """The ``laserbench`` Typer app: every module of :data:`COMMAND_MODULES` registered alike.

    A module's ``app`` without a name merges its command(s) into ``laserbench``; one with a name
    (``experiment``, ``perf``, ``regression``) becomes that command group.
    """
    import importlib

    import typer

    app = typer.Typer(
        add_completion=False,
        no_args_is_help=True,
        help="Physically based test bench for laser-line (sheet-of-light) extraction.",
        pretty_exceptions_enable=False,
    )
    for name in COMMAND_MODULES:
        group = importlib.import_module(f"bench.cli.{name}").app
        _guard_commands(group)
        app.add_typer(group)
    return app


def __getattr__(name: str):
    # ``from bench.cli.main import app`` (tests, CliRunner) builds the app on first use.
    if name == "app":
        return build_app()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _empty_path_option(argv: list[str]) -> str:
    """The first folder option given an empty value (``--out ''`` or ``--out=``), else ""."""
    for i, arg in enumerate(argv):
        if arg == "--":
            break
        for option in _PATH_OPTIONS:
            if arg == f"{option}=" or (arg == option and i + 1 < len(argv) and argv[i + 1] == ""):
                return option
    return ""


def one_line_warning(message, category, filename, lineno, line=None) -> str:
    """``warnings.formatwarning`` of the CLI: a scene's warning is one line, like an error."""
    return f"laserbench: warning: {message}\n"


def run(argv: list[str], prog_name: str | None = None) -> int:
    """Run ``laserbench ARGV`` in this process and return its exit code.

    Everything :func:`main` does except taking over signals and leaving the process: usage
    mistakes (bad option values, unknown options) are one line too. ``prog_name`` names the
    command in messages (default: as invoked, e.g. ``laserbench`` or ``python -m bench.cli``).
    """
    import typer

    from bench.errors import INTERRUPTED_EXIT, USER_ERROR_EXIT

    _failed.clear()
    app = build_app()
    usage_error = _usage_error()
    empty = _empty_path_option(argv)
    if empty:
        # Path('') is '.': an empty --out would write into the current folder.
        typer.echo(f"laserbench: error: {empty} needs a folder, got ''", err=True)
        return USER_ERROR_EXIT
    try:
        result = app(args=list(argv), prog_name=prog_name, standalone_mode=False)
    except KeyboardInterrupt:  # while typer builds the command, before any command runs
        result = INTERRUPTED_EXIT
    except typer.Exit as exc:
        return exc.exit_code
    except usage_error as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `laserbench`: the help text
            typer.echo(exc.format_message(), err=True)
            return USER_ERROR_EXIT
        command = exc.ctx.command_path if exc.ctx else "laserbench"
        message = " ".join(exc.format_message().split())
        typer.echo(f"laserbench: error: {message} (see '{command} --help')", err=True)
        return USER_ERROR_EXIT
    except typer.Abort:
        typer.echo("laserbench: error: aborted", err=True)
        return INTERRUPTED_EXIT
    except Exception as exc:
        if not is_user_error(exc):  # raised while parsing: e.g. an unknown experiment
            raise
        typer.echo(f"laserbench: error: {exc}", err=True)
        return USER_ERROR_EXIT
    if result == INTERRUPTED_EXIT and not _failed:  # typer turns Ctrl-C while parsing into a silent 130
        typer.echo("laserbench: error: interrupted", err=True)
    return result if isinstance(result, int) else 0


def _interrupted_while_starting(number, frame):
    # Ctrl-C while the CLI's libraries import: nothing is written yet, so leave at once with one
    # line (a KeyboardInterrupt here would print an import traceback).
    os.write(2, b"laserbench: error: interrupted\n")
    os._exit(130)


def main() -> None:
    """Console entry point (``laserbench``, ``python -m bench.cli``): run the command, exit."""
    import warnings

    signal.signal(signal.SIGINT, _interrupted_while_starting)
    build_app()  # imports typer and the command modules
    warnings.formatwarning = one_line_warning
    # From here a Ctrl-C is a KeyboardInterrupt that the commands turn into one line and exit 130.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    code = run(sys.argv[1:])
    # The interpreter's last garbage collection walks every object the command leaves behind
    # (~150k after a scan: 0.25-0.4 s of the exit, measured) to free memory the OS takes back
    # anyway; frozen objects are skipped. Outputs are written and closed by now, and atexit
    # handlers still run.
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    main()
