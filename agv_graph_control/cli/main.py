"""The ``agv`` command: one entry point, one module per subcommand.

Each subcommand module exposes ``register(subparsers)``, which adds its parser
and sets ``func`` (a callable taking the parsed namespace and returning the
exit code). Subcommand modules import heavy dependencies (rclpy, matplotlib)
only inside their handlers, so that ``agv --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import io
import os
import sys

#: Subcommand modules, in the order ``agv --help`` lists them.
SUBCOMMAND_MODULES = (
    "agv_graph_control.cli.simulate",
    "agv_graph_control.cli.cspace",
    "agv_graph_control.cli.word",
    "agv_graph_control.cli.run",
    "agv_graph_control.cli.monitor",
    "agv_graph_control.cli.plot",
    "agv_graph_control.cli.bench",
    "agv_graph_control.cli.graph",
    "agv_graph_control.cli.vda5050",
)


class _Parser(argparse.ArgumentParser):
    """argparse, with the README's convention for usage errors too: with ``--json`` among the
    arguments the error is also one JSON object ``{"error": MESSAGE}`` on stdout."""

    json_requested = False
    #: Set on every (sub)subcommand's parser by `_name_commands`.
    _subcommand = False

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        if extras and self._subcommand and not any(
                isinstance(a, argparse._SubParsersAction) for a in self._actions):
            # Report an unknown option with the usage of the command it was given to ('agv plot
            # fleet'), not with the top-level usage argparse would print.
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace, extras

    def error(self, message):
        if _Parser.json_requested:
            from agv_graph_control.cli._common import json_error

            json_error(message)
        super().error(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="agv",
        description="Safe cooperative AGV traffic control on guide-path graphs "
        "(Ghrist & Koditschek), as a math core, simulators and ROS 2 nodes.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    _name_commands(parser)
    return parser


def _name_commands(parser: argparse.ArgumentParser) -> None:
    """Give every (sub)subcommand's namespace its ``prog`` (``agv simulate single``), for errors."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                child.set_defaults(_agv_command=child.prog)
                child._subcommand = True
                _name_commands(child)


def _keep_stdout_for_json() -> None:
    """Give stdout to the JSON alone: whatever writes to file descriptor 1 below Python (Fast DDS
    logs its transport errors there, ``RTPS_TRANSPORT_SHM ... Failed init_port``), and every child
    process started from here, writes to stderr instead; ``sys.stdout`` keeps the real stdout."""
    if sys.stdout is not sys.__stdout__ or sys.stdout is None:
        return  # not the process's own stdout (a test's capture): leave it alone
    try:
        sys.stdout.flush()
        json_out = os.dup(1)
        os.dup2(2, 1)
    except (OSError, ValueError):
        return
    sys.stdout = sys.__stdout__ = io.TextIOWrapper(
        os.fdopen(json_out, "wb", closefd=True), encoding=sys.stdout.encoding,
        errors=sys.stdout.errors, line_buffering=True)


def _printable_streams() -> None:
    """Print what the terminal or pipe cannot encode (a layout named 倉庫 under a latin-1 locale)
    as escapes, instead of ending the command in a UnicodeEncodeError."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError, OSError):
            pass


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        _printable_streams()
    parser = build_parser()
    _Parser.json_requested = "--json" in (sys.argv[1:] if argv is None else argv)
    if _Parser.json_requested and argv is None:
        _keep_stdout_for_json()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    from agv_graph_control.cli._common import COMMAND

    COMMAND.set(getattr(args, "_agv_command", parser.prog))
    try:
        rc = int(func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
        return rc
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `agv ... | head`: the reader left; no traceback, the shell's SIGPIPE code
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
