"""The app's SQLite database: sessions, their interactions, the learner's state, CSV export.

Schema (``SCHEMA``):

``sessions`` — one row per person and session.
    ``id``, ``token`` (the session's random secret; every API call names it), ``participant``,
    ``condition`` (the agent: transfer, sili, rili), ``mode`` (``study`` or ``play``),
    ``dynamics`` (the building rule the participant was asked to follow, free text, may be
    empty), ``planned`` (interactions in a study; NULL in play mode), ``seed``, ``model`` and
    ``model_sha256`` (the checkpoint the robot started from), ``target`` (the robot's tower,
    JSON names bottom to top), ``created_at``, ``finished_at``;
    the interaction on the table now: ``current`` (1-based), ``shown_distances`` (JSON, 4
    floats in ``BLOCK_NAMES`` order), ``shown_choice``, ``shown_explored``, ``shown_at``;
    ``learner_state`` (BLOB: the online learner after arranging ``current``) and ``updated_at``.
    ``(participant, condition)`` is unique among study sessions.

``interactions`` — one row per tower built, keyed ``(session_id, interaction)``.
    ``distances`` (JSON, the arrangement it was built from), ``tower`` (JSON names, bottom to
    top), ``reward``, ``choice``, ``explored``, ``shown_at``, ``submitted_at``.

A submission is one transaction: the interaction row is inserted (the primary key refuses a
second one), and the session moves on to the next arrangement and learner state only if it
still stood at that interaction — so a tower is stored once, together with the state that
learned from it, or not at all. Times are ISO 8601 UTC.

CSV export: ``EXPORT_COLUMNS`` (documented there) — the columns every user-study analysis reads,
whether the towers were built by people in the app or by simulated people.
"""

from __future__ import annotations

import csv
import io
import json
import sqlite3
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

from rili.envs.tower import BLOCK_NAMES

SCHEMA_VERSION = "1"

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS sessions (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    token TEXT NOT NULL UNIQUE,
    participant TEXT NOT NULL,
    condition TEXT NOT NULL,
    mode TEXT NOT NULL CHECK (mode IN ('study', 'play')),
    dynamics TEXT NOT NULL DEFAULT '',
    planned INTEGER CHECK (planned IS NULL OR planned >= 1),
    seed INTEGER NOT NULL,
    model TEXT NOT NULL,
    model_sha256 TEXT NOT NULL,
    target TEXT NOT NULL,
    created_at TEXT NOT NULL,
    finished_at TEXT,
    current INTEGER NOT NULL CHECK (current >= 1),
    shown_distances TEXT NOT NULL,
    shown_choice INTEGER,
    shown_explored INTEGER,
    shown_at TEXT NOT NULL,
    learner_state BLOB NOT NULL,
    updated_at TEXT NOT NULL
);
CREATE UNIQUE INDEX IF NOT EXISTS one_study_session_per_participant_and_condition
    ON sessions (participant, condition) WHERE mode = 'study';
CREATE TABLE IF NOT EXISTS interactions (
    session_id INTEGER NOT NULL REFERENCES sessions (id),
    interaction INTEGER NOT NULL CHECK (interaction >= 1),
    distances TEXT NOT NULL,
    tower TEXT NOT NULL,
    reward REAL NOT NULL,
    choice INTEGER,
    explored INTEGER,
    shown_at TEXT NOT NULL,
    submitted_at TEXT NOT NULL,
    PRIMARY KEY (session_id, interaction)
);
"""

EXPORT_COLUMNS: tuple[str, ...] = (
    "participant",  # the participant id (play sessions: the name given, or "guest")
    "condition",  # the agent: transfer (RILI-Transfer), sili, rili
    "dynamics",  # the building rule the participant was asked to follow (e.g. top-down; may be empty)
    "mode",  # study or play (a simulated study writes "simulated")
    "session",  # the session's number in its database (no token: tokens never leave the server)
    "interaction",  # 1-based index within the session
    "reward",  # tower_reward of the tower: 0 (the robot's tower) .. -800
    "tower",  # the tower built, block names bottom to top, space separated
    "target",  # the robot's desired tower, likewise (never shown to the participant)
    "distance_yellow",  # how far the robot pushed each block towards the person (0..1, 1 = at the person)
    "distance_red",
    "distance_green",
    "distance_purple",
    "explored",  # RILI-Transfer drew this arrangement at random (1) or chose its best (0); empty otherwise
    "shown_at",  # when the arrangement was shown (ISO 8601 UTC)
    "submitted_at",  # when the tower was submitted
    "build_seconds",  # submitted_at - shown_at
)
"""The CSV columns of ``rili app export`` and of the simulated user study, in order (see the comments)."""


def now() -> str:
    """The current time, ISO 8601 UTC with milliseconds."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


class Conflict(Exception):
    """The session is no longer where the request assumed (a stale or repeated submission)."""


@dataclass
class Session:
    """A ``sessions`` row (without the learner state unless asked for)."""

    id: int
    token: str
    participant: str
    condition: str
    mode: str
    dynamics: str
    planned: int | None
    seed: int
    model: str
    model_sha256: str
    target: list[str]
    created_at: str
    finished_at: str | None
    current: int
    shown_distances: list[float]
    shown_choice: int | None
    shown_explored: bool | None
    shown_at: str
    updated_at: str
    learner_state: bytes | None = None

    @property
    def finished(self) -> bool:
        return self.finished_at is not None


class Store:
    """The database at ``path`` (created with its schema if new).

    Each call opens its own connection, so the store can be used from the server's worker
    threads; WAL journaling and ``synchronous=FULL`` make every committed submission survive a
    killed server.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as db:
            db.executescript(SCHEMA)
            row = db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            if row is None:
                db.execute("INSERT INTO meta (key, value) VALUES ('schema_version', ?)", (SCHEMA_VERSION,))
            elif row[0] != SCHEMA_VERSION:
                raise ValueError(f"{self.path} has schema version {row[0]}; this rili reads version {SCHEMA_VERSION}")

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        # Autocommit (isolation_level=None): a single statement is its own transaction, and
        # record() opens an explicit one.
        db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        try:
            try:
                db.execute("PRAGMA journal_mode = WAL")
            except sqlite3.DatabaseError as exc:
                raise ValueError(f"{self.path} is not a usable SQLite database: {exc}") from None
            db.execute("PRAGMA synchronous = FULL")
            db.execute("PRAGMA foreign_keys = ON")
            db.row_factory = sqlite3.Row
            yield db
        finally:
            db.close()

    # ------------------------------------------------------------- sessions
    def create_session(self, *, token: str, participant: str, condition: str, mode: str, dynamics: str,
                       planned: int | None, seed: int, model: str, model_sha256: str, target: Sequence[str],
                       distances: Sequence[float], choice: int | None, explored: bool | None,
                       learner_state: bytes) -> Session:
        """Insert a new session showing its first arrangement; ``Conflict`` if a study participant repeats."""
        t = now()
        try:
            with self._connect() as db:
                db.execute(
                    "INSERT INTO sessions (token, participant, condition, mode, dynamics, planned, seed, model, "
                    "model_sha256, target, created_at, current, shown_distances, shown_choice, shown_explored, "
                    "shown_at, learner_state, updated_at) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 1, ?, ?, ?, ?, ?, ?)",
                    (token, participant, condition, mode, dynamics, planned, seed, model, model_sha256,
                     json.dumps(list(target)), t, json.dumps([float(d) for d in distances]), choice,
                     None if explored is None else int(explored), t, sqlite3.Binary(learner_state), t))
        except sqlite3.IntegrityError as exc:
            if "participant" in str(exc) or "sessions.participant" in str(exc):
                raise Conflict(f"participant {participant!r} already has a study session in condition "
                               f"{condition!r}; continue it from the browser it began in, or use another id") from None
            raise
        session = self.session(token)
        assert session is not None
        return session

    def session(self, token: str, with_state: bool = False) -> Session | None:
        """The session with this token, or None."""
        columns = "*" if with_state else ", ".join(f for f in Session.__dataclass_fields__ if f != "learner_state")
        with self._connect() as db:
            row = db.execute(f"SELECT {columns} FROM sessions WHERE token = ?", (token,)).fetchone()
        return None if row is None else _session(row)

    def interactions(self, session_id: int) -> list[dict[str, Any]]:
        """The session's stored interactions, in order (JSON fields decoded)."""
        with self._connect() as db:
            rows = db.execute("SELECT * FROM interactions WHERE session_id = ? ORDER BY interaction",
                              (session_id,)).fetchall()
        return [_interaction(row) for row in rows]

    def record(self, session: Session, *, tower: Sequence[str], reward: float, next_distances: Sequence[float] | None,
               next_choice: int | None, next_explored: bool | None, learner_state: bytes) -> None:
        """Store the tower built for ``session.current`` and move the session on, in one transaction.

        ``next_distances`` is the next arrangement, or ``None`` when this was the last
        interaction (the session is then finished). Raises :class:`Conflict` — and stores
        nothing — if that interaction was already recorded or the session moved on meanwhile.
        """
        t = now()
        with self._connect() as db:
            db.execute("BEGIN IMMEDIATE")  # take the write lock before reading: no interleaving
            try:
                row = db.execute("SELECT current, finished_at FROM sessions WHERE id = ?", (session.id,)).fetchone()
                if row is None or row["current"] != session.current or row["finished_at"] is not None:
                    raise Conflict(f"interaction {session.current} was already submitted")
                db.execute(
                    "INSERT INTO interactions (session_id, interaction, distances, tower, reward, choice, explored, "
                    "shown_at, submitted_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (session.id, session.current, json.dumps(session.shown_distances), json.dumps(list(tower)),
                     float(reward), session.shown_choice,
                     None if session.shown_explored is None else int(session.shown_explored), session.shown_at, t))
                if next_distances is None:
                    db.execute("UPDATE sessions SET finished_at = ?, learner_state = ?, updated_at = ? WHERE id = ?",
                               (t, sqlite3.Binary(learner_state), t, session.id))
                else:
                    db.execute(
                        "UPDATE sessions SET current = current + 1, shown_distances = ?, shown_choice = ?, "
                        "shown_explored = ?, shown_at = ?, learner_state = ?, updated_at = ? WHERE id = ?",
                        (json.dumps([float(d) for d in next_distances]), next_choice,
                         None if next_explored is None else int(next_explored), t, sqlite3.Binary(learner_state),
                         t, session.id))
                db.execute("COMMIT")
            except sqlite3.IntegrityError:
                db.execute("ROLLBACK")
                raise Conflict(f"interaction {session.current} was already submitted") from None
            except BaseException:
                db.execute("ROLLBACK")
                raise

    # --------------------------------------------------------------- export
    def export_rows(self) -> list[dict[str, Any]]:
        """Every stored interaction as a dict of ``EXPORT_COLUMNS``, by session then interaction."""
        with self._connect() as db:
            rows = db.execute(
                "SELECT s.id AS session, s.participant, s.condition, s.dynamics, s.mode, s.target, i.* "
                "FROM interactions i JOIN sessions s ON s.id = i.session_id ORDER BY s.id, i.interaction").fetchall()
        out = []
        for row in rows:
            i = _interaction(row)
            out.append(export_row(participant=row["participant"], condition=row["condition"],
                                  dynamics=row["dynamics"], mode=row["mode"], session=row["session"],
                                  interaction=i["interaction"], reward=i["reward"], tower=i["tower"],
                                  target=json.loads(row["target"]), distances=i["distances"], explored=i["explored"],
                                  shown_at=i["shown_at"], submitted_at=i["submitted_at"]))
        return out

    def export_csv(self, out: str | Path) -> int:
        """Write every stored interaction to the CSV ``out`` (``EXPORT_COLUMNS``); the number of rows."""
        rows = self.export_rows()
        write_csv(rows, out)
        return len(rows)


def export_row(*, participant: str, condition: str, dynamics: str, mode: str, session: int | str, interaction: int,
               reward: float, tower: Sequence[Any], target: Sequence[Any], distances: Sequence[float],
               explored: bool | None = None, shown_at: str = "", submitted_at: str = "") -> dict[str, Any]:
    """One CSV row of ``EXPORT_COLUMNS``; towers as block names or indices, bottom to top."""
    names = lambda blocks: " ".join(b if isinstance(b, str) else BLOCK_NAMES[b] for b in blocks)  # noqa: E731
    seconds = ""
    if shown_at and submitted_at:
        seconds = f"{(datetime.fromisoformat(submitted_at) - datetime.fromisoformat(shown_at)).total_seconds():.3f}"
    # + 0.0: a tower built right costs -0.0, written "0" as the store's own copy of it is
    row = {"participant": participant, "condition": condition, "dynamics": dynamics, "mode": mode,
           "session": session, "interaction": int(interaction), "reward": f"{float(reward) + 0.0:g}",
           "tower": names(tower), "target": names(target),
           **{f"distance_{name}": f"{float(d):.6f}" for name, d in zip(BLOCK_NAMES, distances)},
           "explored": "" if explored is None else int(bool(explored)),
           "shown_at": shown_at, "submitted_at": submitted_at, "build_seconds": seconds}
    assert tuple(row) == EXPORT_COLUMNS
    return row


def write_csv(rows: Iterable[Mapping[str, Any]], out: str | Path) -> Path:
    """Write rows of ``EXPORT_COLUMNS`` to ``out`` atomically."""
    from rili.io import atomic_write_text

    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(EXPORT_COLUMNS), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    return atomic_write_text(out, text.getvalue())


def _session(row: sqlite3.Row) -> Session:
    d = dict(row)
    d["target"] = json.loads(d["target"])
    d["shown_distances"] = json.loads(d["shown_distances"])
    d["shown_explored"] = None if d["shown_explored"] is None else bool(d["shown_explored"])
    if d.get("learner_state") is not None:
        d["learner_state"] = bytes(d["learner_state"])
    return Session(**d)


def _interaction(row: sqlite3.Row) -> dict[str, Any]:
    d = {k: row[k] for k in ("session_id", "interaction", "reward", "choice", "explored", "shown_at", "submitted_at")}
    d["distances"] = json.loads(row["distances"])
    d["tower"] = json.loads(row["tower"])
    d["explored"] = None if d["explored"] is None else bool(d["explored"])
    return d
