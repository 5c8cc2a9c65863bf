"""The ``meshmark`` command line: a thin layer over the library.

Every sub-command is one ``_cmd_*`` function taking the parsed arguments and returning the exit status.
Bad input raises :class:`~meshmark.errors.MeshmarkError` somewhere below; :func:`main` turns it into a
single ``meshmark: error: …`` line on stderr and exit status 2 — never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys

from meshmark.errors import MeshmarkError


def _print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


# --- sub-commands ----------------------------------------------------------------------------
# (each helper adds its _cmd_* function here and registers it in build_parser below)


# --- parser ----------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="meshmark",
        description="Robust blind watermarking of 3D triangle meshes.",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress output on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    # registrations: one block per sub-command
    return parser




def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed a one-line usage error
        return 2 if exc.code not in (0, None) else 0
    try:
        return int(args.func(args) or 0)
    except MeshmarkError as exc:
        print(f"meshmark: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"meshmark: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("meshmark: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
