"""``rili app`` (serve the page, see :mod:`rili.app`) and ``rili app export`` (the database as CSV)."""

from __future__ import annotations

import argparse

from rili.app import CONDITIONS  # not rili.app.learner: `rili --help` stays light

HELP = "a browser app in which you build the towers and the robot adapts (Tower)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", nargs="?", default="serve", choices=("serve", "export"),
                        help="serve the app (default), or export the database to CSV")
    parser.add_argument("--model", metavar="DIR",
                        help="trained Tower models: a folder with rili/ and sili/ run folders, or one run folder "
                             "(default: the models shipped in rili/models/tower)")
    parser.add_argument("--agent", default="transfer",
                        help=f"the default condition, one of {', '.join(CONDITIONS)} "
                             "(default transfer = RILI-Transfer)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--db", default="rili-app.sqlite", help="the SQLite database (default ./rili-app.sqlite)")
    parser.add_argument("--out", help="export: the CSV to write (default results.csv)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    if args.action == "export":
        from rili.app.store import Store

        if not Path(args.db).exists():
            raise ValueError(f"no database at {args.db}")
        out = args.out or "results.csv"
        n = Store(args.db).export_csv(out)
        print(f"wrote {out}: {n} interactions")
        return 0
    if args.out:
        raise ValueError("--out is for `rili app export`")
    from rili.app.server import serve

    serve(args.db, args.model, args.agent, args.host, args.port)
    return 0
