"""The app's web server: one page (``static/``) and a small JSON API over :mod:`rili.app.store`.

Endpoints (every error is HTTP 4xx with ``{"error": message, "field": ..., "accepted": ...}``):

``GET /``
    The page. ``GET /static/...``: its script and style sheet.
``GET /api/config``
    The blocks (names, colours), the conditions this server can run, the default condition,
    the default study length and the building rules an experimenter may instruct.
``POST /api/sessions``
    Start a session: ``{"mode": "play" | "study", "participant": str, "condition": str,
    "interactions": int, "dynamics": str, "seed": int}`` (all optional in play mode; a study
    needs ``participant``). Returns the session's state, with its ``token``.
``GET /api/sessions/{token}``
    The session's state: the interaction on the table and its block distances, how many were
    built, whether it is finished; outside study mode also the rewards so far.
``POST /api/sessions/{token}/towers``
    Submit the tower built: ``{"interaction": int, "tower": [4 block names, bottom first]}``.
    The robot scores it, learns and arranges the next interaction; returns the new state
    (outside study mode with the reward). A tower that is not a permutation of the four blocks
    or names an unknown block is 422; one for an interaction that is not the one on the table
    (stale, repeated, or in a finished session) is 409; nothing is stored then.

The token is the only handle on a session (no endpoint lists sessions), so a participant can
read nothing but their own. The robot's target tower is never sent to the page.
"""

# No `from __future__ import annotations` here: FastAPI reads the handlers' annotations
# (Request) at run time, and they are imported inside create_app.

import re
import secrets
import threading
from pathlib import Path
from typing import Any

from rili.app import CONDITIONS
from rili.app.learner import tower_names
from rili.app.models import Models
from rili.app.store import Conflict, Session, Store
from rili.envs.tower import BLOCK_COLORS, BLOCK_NAMES, FILL_ORDERS

STATIC_DIR = Path(__file__).resolve().parent / "static"
STUDY_INTERACTIONS = 35  # the paper's user study: 35 interactions per participant
MAX_INTERACTIONS = 1000  # the longest study a form may ask for
PARTICIPANT_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
MODES = ("play", "study")


class AppError(Exception):
    """A request the app refuses: HTTP ``status`` with a JSON body naming the problem."""

    def __init__(self, status: int, message: str, field: str | None = None, accepted: Any = None) -> None:
        super().__init__(message)
        self.status, self.message, self.field, self.accepted = status, message, field, accepted

    def body(self) -> dict[str, Any]:
        out: dict[str, Any] = {"error": self.message}
        if self.field is not None:
            out["field"] = self.field
        if self.accepted is not None:
            out["accepted"] = self.accepted
        return out


class TowerApp:
    """The app's logic, independent of HTTP: sessions, submissions, and their storage.

    Args:
        store: the database.
        models: the trained models the robot starts from.
        default_condition: the agent a session gets when none is asked for.
    """

    def __init__(self, store: Store, models: Models, default_condition: str = "transfer") -> None:
        models.check_condition(default_condition)
        self.store, self.models, self.default_condition = store, models, default_condition
        self._locks: dict[str, threading.Lock] = {}
        self._locks_guard = threading.Lock()

    def _lock(self, token: str) -> threading.Lock:
        # One submission per session at a time: the learner update is not free, and a second
        # request for the same interaction must wait and then see it already stored.
        with self._locks_guard:
            return self._locks.setdefault(token, threading.Lock())

    def config(self) -> dict[str, Any]:
        """What the page needs before a session starts."""
        return {
            "blocks": [{"name": n, "color": "#%02x%02x%02x" % c} for n, c in zip(BLOCK_NAMES, BLOCK_COLORS)],
            "conditions": self.models.conditions,
            "default_condition": self.default_condition,
            "study_interactions": STUDY_INTERACTIONS,
            "max_interactions": MAX_INTERACTIONS,
            "dynamics": list(FILL_ORDERS),
        }

    # ------------------------------------------------------------ sessions
    def create(self, request: dict[str, Any]) -> dict[str, Any]:
        """Start a session (see ``POST /api/sessions``); its state with the token."""
        if not isinstance(request, dict):
            raise AppError(422, "the request body must be a JSON object")
        known = {"mode", "participant", "condition", "interactions", "dynamics", "seed"}
        unknown = sorted(set(request) - known)
        if unknown:
            raise AppError(422, f"unknown field(s) {', '.join(unknown)}", field=unknown[0], accepted=sorted(known))
        mode = request.get("mode", "play")
        if mode not in MODES:
            raise AppError(422, f"unknown mode {mode!r}", field="mode", accepted=list(MODES))
        condition = request.get("condition") or self.default_condition
        if condition not in self.models.conditions:
            raise AppError(422, f"unknown or unavailable condition {condition!r}", field="condition",
                           accepted=self.models.conditions)
        participant = request.get("participant")
        if participant in (None, "") and mode == "play":
            participant = "guest"
        if not isinstance(participant, str) or not PARTICIPANT_PATTERN.match(participant):
            raise AppError(422, "a study needs a participant id: 1-64 letters, digits, '_', '.' or '-', "
                                f"starting with a letter or digit; got {participant!r}", field="participant",
                           accepted="[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
        planned = None
        if mode == "study":
            planned = request.get("interactions", STUDY_INTERACTIONS)
            if not _is_int(planned) or not 1 <= planned <= MAX_INTERACTIONS:
                raise AppError(422, f"interactions must be an integer in 1..{MAX_INTERACTIONS}, got {planned!r}",
                               field="interactions", accepted=f"1..{MAX_INTERACTIONS}")
        elif request.get("interactions") is not None:
            raise AppError(422, "interactions is for study mode only (play has no end)", field="interactions")
        dynamics = request.get("dynamics") or ""
        if not isinstance(dynamics, str) or len(dynamics) > 64:
            raise AppError(422, f"dynamics must be a short text (e.g. one of {', '.join(FILL_ORDERS)})",
                           field="dynamics", accepted=list(FILL_ORDERS))
        seed = request.get("seed")
        if seed is None:
            seed = secrets.randbelow(2**31)
        elif not _is_int(seed) or not 0 <= seed < 2**63:
            raise AppError(422, f"seed must be a non-negative integer, got {seed!r}", field="seed")

        learner = self.models.new_learner(condition, seed)
        proposal = learner.propose()
        model = self.models.model(condition)
        try:
            session = self.store.create_session(
                token=secrets.token_urlsafe(24), participant=participant, condition=condition, mode=mode,
                dynamics=dynamics, planned=planned, seed=seed, model=str(model.path), model_sha256=model.sha256,
                target=tower_names(learner.target), distances=proposal.distances, choice=proposal.choice,
                explored=proposal.explored, learner_state=learner.to_bytes())
        except Conflict as exc:
            raise AppError(409, str(exc), field="participant") from None
        return self.state(session, token=True)

    def get(self, token: str) -> dict[str, Any]:
        """The state of the session with this token (see ``GET /api/sessions/{token}``)."""
        return self.state(self._session(token))

    def submit(self, token: str, request: dict[str, Any]) -> dict[str, Any]:
        """Store the tower built, let the robot learn, arrange the next interaction; the new state."""
        if not isinstance(request, dict):
            raise AppError(422, "the request body must be a JSON object")
        unknown = sorted(set(request) - {"interaction", "tower"})
        if unknown:
            raise AppError(422, f"unknown field(s) {', '.join(unknown)}", field=unknown[0],
                           accepted=["interaction", "tower"])
        index = request.get("interaction")
        if not _is_int(index):
            raise AppError(422, f"interaction must be the integer index of the interaction on the table, got {index!r}",
                           field="interaction")
        tower = parse_tower(request.get("tower"))
        with self._lock(token):
            session = self._session(token, with_state=True)
            self._check_current(session, index)
            learner = self.models.restore(session.condition, session.learner_state)
            reward = learner.observe([BLOCK_NAMES.index(b) for b in tower])
            last = session.planned is not None and session.current >= session.planned
            proposal = None if last else learner.propose()
            try:
                self.store.record(session, tower=tower, reward=reward,
                                  next_distances=None if proposal is None else proposal.distances,
                                  next_choice=None if proposal is None else proposal.choice,
                                  next_explored=None if proposal is None else proposal.explored,
                                  learner_state=learner.to_bytes())
            except Conflict:
                # Another process took this interaction in between: say what is current now.
                self._check_current(self._session(token), index)
                raise
        state = self.state(self._session(token))
        state["submitted"] = {"interaction": index, "tower": tower}
        if session.mode != "study":
            state["submitted"]["reward"] = reward
        return state

    # ------------------------------------------------------------- helpers
    def _session(self, token: str, with_state: bool = False) -> Session:
        session = self.store.session(token, with_state=with_state) if isinstance(token, str) else None
        if session is None:
            raise AppError(404, "no session with this token (it may belong to another database)", field="token")
        return session

    @staticmethod
    def _check_current(session: Session, index: int) -> None:
        if session.finished:
            raise AppError(409, f"this session is finished ({session.planned} interactions); nothing more is stored",
                           field="interaction", accepted=[])
        if index != session.current:
            why = "was already submitted" if index < session.current else "has not been shown yet"
            raise AppError(409, f"interaction {index} {why}; the interaction on the table is {session.current}",
                           field="interaction", accepted=[session.current])

    def state(self, session: Session, token: bool = False) -> dict[str, Any]:
        """What the page shows of a session (the token only right after creation)."""
        done = self.store.interactions(session.id)
        out: dict[str, Any] = {
            "mode": session.mode,
            "participant": session.participant,
            "condition": session.condition,
            "planned": session.planned,
            "built": len(done),
            "finished": session.finished,
            "interaction": None if session.finished else session.current,
            "blocks": None if session.finished else [
                {"name": n, "distance": d} for n, d in zip(BLOCK_NAMES, session.shown_distances)],
        }
        if session.mode != "study":  # a study participant sees no rewards
            out["rewards"] = [row["reward"] for row in done]
            out["towers"] = [row["tower"] for row in done]
        if token:
            out["token"] = session.token
        return out


def parse_tower(value: Any) -> list[str]:
    """The submitted tower as 4 block names, bottom first; AppError (422) naming what is wrong."""
    accepted = list(BLOCK_NAMES)
    if not isinstance(value, list):
        raise AppError(422, f"tower must be a list of the 4 block names, bottom first; got {value!r}",
                       field="tower", accepted=accepted)
    names = []
    for item in value:
        name = item.lower() if isinstance(item, str) else item
        if name not in BLOCK_NAMES:
            raise AppError(422, f"unknown block {item!r} in tower", field="tower", accepted=accepted)
        names.append(name)
    if len(names) != len(BLOCK_NAMES) or len(set(names)) != len(names):
        missing = [b for b in BLOCK_NAMES if b not in names]
        repeated = sorted({b for b in names if names.count(b) > 1})
        detail = "; ".join(x for x in (f"missing {', '.join(missing)}" if missing else "",
                                       f"repeated {', '.join(repeated)}" if repeated else "") if x)
        raise AppError(422, f"tower must use each of the {len(BLOCK_NAMES)} blocks exactly once ({detail})",
                       field="tower", accepted=accepted)
    return names


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


# ----------------------------------------------------------------- FastAPI
def create_app(db: str | Path, model_dir: str | Path | None = None, condition: str = "transfer"):
    """The FastAPI application serving the page and the API over the database ``db``."""
    import torch
    from fastapi import FastAPI, Request
    from fastapi.responses import FileResponse, JSONResponse
    from fastapi.staticfiles import StaticFiles
    from starlette.concurrency import run_in_threadpool

    torch.set_num_threads(1)  # small networks, one request at a time: threads would only contend
    models = Models(model_dir)
    logic = TowerApp(Store(db), models, condition)
    models.warm_up(condition)
    api = FastAPI(title="rili tower app", docs_url=None, redoc_url=None, openapi_url=None)
    api.state.logic = logic

    @api.exception_handler(AppError)
    async def _app_error(_request: Request, exc: AppError) -> JSONResponse:
        return JSONResponse(exc.body(), status_code=exc.status)

    async def _json(request: Request) -> Any:
        try:
            return await request.json()
        except Exception:  # an empty or malformed body
            raise AppError(422, "the request body must be JSON") from None

    @api.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-store"})

    api.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @api.get("/api/config")
    def config() -> dict[str, Any]:
        return logic.config()

    # The torch work runs in the thread pool, so that it does not block the event loop.
    @api.post("/api/sessions", status_code=201)
    async def create(request: Request) -> JSONResponse:
        body = await _json(request)
        return JSONResponse(await run_in_threadpool(logic.create, body), status_code=201)

    @api.get("/api/sessions/{token}")
    def get(token: str) -> dict[str, Any]:
        return logic.get(token)

    @api.post("/api/sessions/{token}/towers")
    async def submit(token: str, request: Request) -> dict[str, Any]:
        body = await _json(request)
        return await run_in_threadpool(logic.submit, token, body)

    return api


def serve(db: str | Path, model_dir: str | Path | None = None, condition: str = "transfer",
          host: str = "127.0.0.1", port: int = 8000) -> None:
    """Run the app with uvicorn until interrupted."""
    import uvicorn

    if not 0 < port < 65536:
        raise ValueError(f"--port must lie in 1..65535, got {port}")
    if condition not in CONDITIONS:
        raise ValueError(f"unknown --agent {condition!r}; accepted: {', '.join(CONDITIONS)}")
    app = create_app(db, model_dir, condition)
    print(f"rili app: http://{host}:{port}/  (database {Path(db).resolve()}, agent {condition})", flush=True)
    uvicorn.run(app, host=host, port=port, log_level="warning")
