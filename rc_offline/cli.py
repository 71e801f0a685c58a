"""``rc-offline`` command line: parse and dispatch only.

Each domain module contributes its subcommands through ``add_commands(subparsers)``; a
handler returns an exit code. User errors (:class:`RcOfflineError`) print one line; so do
the OS errors of writes (disk full, quota, read-only, no permission, I/O error): the write
paths turn them into :class:`rc_offline.errors.WriteError` naming the output, and any that
reach this level untranslated get one line from the exception itself (its file, if known).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from rc_offline.errors import RcOfflineError, os_error_line

# Modules that contribute subcommands; each has add_commands(subparsers).
COMMAND_MODULES = (
    "rc_offline.data.commands",
    "rc_offline.transfer.commands",
    "rc_offline.experiments.commands",
    "rc_offline.envs.commands",
)


def build_parser() -> argparse.ArgumentParser:
    from rc_offline import __version__

    parser = argparse.ArgumentParser(
        prog="rc-offline",
        description="Transfer robot policies across robots and tasks by reward compensation.")
    parser.add_argument("--version", action="version", version=f"rc-offline {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            # a module (or its package) not written yet is skipped; a missing dependency is not
            parts = name.split(".")
            if err.name not in {".".join(parts[:i]) for i in range(2, len(parts) + 1)}:
                raise
            continue
        module.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 0
    try:
        return int(args.handler(args) or 0)
    except RcOfflineError as err:
        print(f"rc-offline {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rc-offline {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader left (`rc-offline worlds | head`): not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no flush error at exit
        return 0
    except Exception as err:  # OSError, or safetensors' error that hides the errno in its text
        line = os_error_line(err)
        if line is None:
            raise  # a bug: keep its traceback
        print(f"rc-offline {args.command}: error: {line}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
