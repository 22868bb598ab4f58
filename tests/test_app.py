"""The Tower app: learners split into propose/observe, the database, every API endpoint, a
restarted server, and a person (a script) building towers in a real headless browser."""

import copy
import csv
import itertools
import json
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("fastapi")
from fastapi.testclient import TestClient  # noqa: E402

from rili.app.learner import PersonTowerEnv, TransferLearner, fill_order_of, simulate_person  # noqa: E402
from rili.app.models import DEFAULT_MODEL_DIR, Models  # noqa: E402
from rili.app.server import STATIC_DIR, create_app  # noqa: E402
from rili.app.store import EXPORT_COLUMNS, Store  # noqa: E402
from rili.envs.tower import BLOCK_NAMES, FILL_ORDERS, build_tower, tower_reward  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
E2E_DIR = ROOT / "tests" / "e2e"
CHROMIUM = "/usr/bin/chromium"
GOOD = ["yellow", "red", "green", "purple"]


@pytest.fixture(scope="module")
def models():
    return Models()  # the models shipped in the package


@pytest.fixture(scope="module")
def app(models, tmp_path_factory):
    api = create_app(tmp_path_factory.mktemp("app") / "app.sqlite")
    api.state.logic.models = models  # share the loaded models across this module's tests
    return api


@pytest.fixture
def client(app):
    return TestClient(app)


def start(client, **request):
    r = client.post("/api/sessions", json=request)
    assert r.status_code == 201, r.text
    return r.json()


def person_tower(state, rule="ends-in"):
    """The tower a noiseless person following ``rule`` builds from the blocks on the table."""
    distances = [b["distance"] for b in state["blocks"]]
    tower = build_tower(distances, FILL_ORDERS[rule], 0.0, np.random.default_rng(0))
    return [BLOCK_NAMES[b] for b in tower]


def submit(client, state, token, tower=None):
    return client.post(f"/api/sessions/{token}/towers",
                       json={"interaction": state["interaction"], "tower": tower or person_tower(state)})


# ---------------------------------------------------------------- learners
def test_the_shipped_models_serve_every_condition(models):
    assert models.conditions == ["transfer", "sili", "rili"]
    for algo in ("rili", "sili"):
        folder = DEFAULT_MODEL_DIR / algo
        assert (folder / "checkpoint.pt").stat().st_size < 4_000_000  # the package stays small
        assert json.loads((folder / "run.json").read_text())["interactions_trained"] > 0
        assert (folder / "bank.pt").exists()


def test_critic_weights_map_between_the_two_layouts():
    from rili.agents.networks import TwinCritic
    from rili.app.models import portable_critic

    ours = TwinCritic(6, 4, 8).state_dict()
    separate = {f"q{q}.{2 * i}.{p}": None for q in (1, 2) for i in range(3) for p in ("weight", "bias")}
    stacked = {f"{p}.{i}": None for i in range(3) for p in ("weights", "biases")}
    other = stacked if "q1.0.weight" in ours else separate
    there = portable_critic(ours, other)
    assert set(there) == set(other)
    back = portable_critic(there, ours)
    assert set(back) == set(ours) and all(torch.equal(back[k], ours[k]) for k in ours)


def test_fill_order_rebuilds_any_tower_from_any_distances():
    rng = np.random.default_rng(1)
    for distances in ([0.9, 0.6, 0.3, 0.0], rng.random(4).tolist(), [0.5, 0.5, 0.2, 0.5]):  # ties too
        for tower in itertools.permutations(range(4)):
            fill = fill_order_of(distances, tower)
            assert build_tower(distances, fill, 0.0, rng) == tower
            env = PersonTowerEnv()
            obs, _ = env.build_person(distances, tower)
            _, reward, _, truncated, info = env.step(np.asarray(distances))
            assert info["tower"] == tower and truncated and reward == tower_reward(tower, (0, 1, 2, 3))


def test_transfer_learner_is_rili_transfer_step_for_step(models):
    """With a simulated person, the app's split learner gives exactly Transfer.interact's rewards."""
    from rili.agents.bank import build_bank
    from rili.agents.transfer import Transfer

    base = models.model("transfer").agent
    bank = build_bank(base.buffer, 8, seed=3)  # as Transfer(seed=3) builds it; small: k-means is slow
    env = base.make_env(partner="ends-in", switch_prob=0.0)
    reference = Transfer(copy.deepcopy(base), env, bank_size=8, seed=3)
    expected = [reference.interact()["reward"] for _ in range(12)]
    learner = TransferLearner(copy.deepcopy(base), bank, seed=3)
    # simulate_person seeds its person like Transfer seeds its env (reset(seed=seed)).
    assert simulate_person(learner, "ends-in", 12, seed=3) == expected


@pytest.mark.parametrize("condition", ["transfer", "sili"])
def test_restored_learner_matches_one_never_saved(models, condition):
    a = models.new_learner(condition, seed=9)
    b = models.new_learner(condition, seed=9)
    towers = [(3, 2, 1, 0), (0, 1, 2, 3), (1, 0, 3, 2), (2, 3, 0, 1), (0, 3, 1, 2)]
    for tower in towers:
        pa = a.propose()
        b = models.restore(condition, b.to_bytes())  # as if the server restarted before every interaction
        assert b.propose() == pa
        assert a.observe(tower) == b.observe(tower)
    assert a.propose() == models.restore(condition, b.to_bytes()).propose()


# -------------------------------------------------------------------- API
def test_config_and_page(client):
    cfg = client.get("/api/config").json()
    assert [b["name"] for b in cfg["blocks"]] == list(BLOCK_NAMES)
    assert cfg["conditions"] == ["transfer", "sili", "rili"] and cfg["default_condition"] == "transfer"
    assert cfg["study_interactions"] == 35
    page = client.get("/")
    assert page.status_code == 200 and "Build a tower" in page.text
    for name in ("app.js", "style.css"):
        assert client.get(f"/static/{name}").status_code == 200
    assert {p.name for p in STATIC_DIR.iterdir()} >= {"index.html", "app.js", "style.css"}


def test_play_session_shows_rewards_and_never_the_target(client):
    s = start(client, mode="play", seed=1)
    token = s.pop("token")
    assert s["mode"] == "play" and s["participant"] == "guest" and s["interaction"] == 1 and s["built"] == 0
    assert [b["name"] for b in s["blocks"]] == list(BLOCK_NAMES)
    assert all(0.0 <= b["distance"] <= 1.0 for b in s["blocks"])
    tower = person_tower(s)
    r = submit(client, s, token, tower)
    assert r.status_code == 200, r.text
    out = r.json()
    reward = tower_reward([BLOCK_NAMES.index(b) for b in tower], (0, 1, 2, 3))
    assert out["submitted"] == {"interaction": 1, "tower": tower, "reward": reward}
    assert out["rewards"] == [reward] and out["towers"] == [tower]
    assert out["interaction"] == 2 and out["built"] == 1 and not out["finished"]
    assert "token" not in out and "target" not in json.dumps(out)
    assert client.get(f"/api/sessions/{token}").json() == {k: v for k, v in out.items() if k != "submitted"}


def test_study_session_runs_to_its_end_without_rewards(client, app):
    s = start(client, mode="study", participant="P-study", condition="sili", interactions=3, dynamics="top-down")
    token = s["token"]
    assert s["planned"] == 3 and "rewards" not in s
    for i in range(1, 4):
        r = submit(client, s, token)
        assert r.status_code == 200, r.text
        s = r.json()
        assert "rewards" not in s and "reward" not in s["submitted"]
    assert s["finished"] and s["built"] == 3 and s["interaction"] is None and s["blocks"] is None
    r = submit(client, {"interaction": 3, "blocks": None}, token, GOOD)
    assert r.status_code == 409 and "finished" in r.json()["error"]
    r = submit(client, {"interaction": 4}, token, GOOD)
    assert r.status_code == 409
    store = app.state.logic.store
    session = store.session(token)
    rows = store.interactions(session.id)
    assert [row["interaction"] for row in rows] == [1, 2, 3]
    assert session.condition == "sili" and session.dynamics == "top-down" and session.finished
    # Once per participant and condition.
    r = client.post("/api/sessions", json={"mode": "study", "participant": "P-study", "condition": "sili"})
    assert r.status_code == 409 and r.json()["field"] == "participant"


@pytest.mark.parametrize("request_body, field", [
    ({"mode": "game"}, "mode"),
    ({"mode": "play", "condition": "lili"}, "condition"),
    ({"mode": "study"}, "participant"),
    ({"mode": "study", "participant": "no spaces please"}, "participant"),
    ({"mode": "study", "participant": "p1", "interactions": 0}, "interactions"),
    ({"mode": "study", "participant": "p1", "interactions": "35"}, "interactions"),
    ({"mode": "play", "interactions": 5}, "interactions"),
    ({"mode": "play", "seed": -1}, "seed"),
    ({"mode": "play", "colour": "red"}, "colour"),
])
def test_bad_session_requests_are_refused_by_name(client, request_body, field):
    r = client.post("/api/sessions", json=request_body)
    assert r.status_code == 422
    body = r.json()
    assert body["field"] == field and body["error"]
    if field in ("mode", "condition", "colour"):
        assert body["accepted"]


def test_malformed_bodies_and_unknown_tokens(client):
    r = client.post("/api/sessions", content=b"{not json", headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and "JSON" in r.json()["error"]
    r = client.post("/api/sessions", json=["play"])
    assert r.status_code == 422
    assert client.get("/api/sessions/not-a-token").status_code == 404
    r = client.post("/api/sessions/not-a-token/towers", json={"interaction": 1, "tower": GOOD})
    assert r.status_code == 404 and r.json()["field"] == "token"


@pytest.mark.parametrize("tower, why", [
    (["yellow", "red", "green"], "exactly once"),
    (["yellow", "red", "green", "purple", "yellow"], "exactly once"),
    (["yellow", "red", "green", "green"], "repeated green"),
    (["yellow", "red", "green", "blue"], "unknown block 'blue'"),
    ([0, 1, 2, 3], "unknown block 0"),
    ("yellow red green purple", "list"),
    (None, "list"),
])
def test_bad_towers_are_refused_and_nothing_is_stored(client, app, tower, why):
    s = start(client, mode="play", seed=2)
    r = client.post(f"/api/sessions/{s['token']}/towers", json={"interaction": 1, "tower": tower})
    assert r.status_code == 422
    body = r.json()
    assert why in body["error"] and body["field"] == "tower" and body["accepted"] == list(BLOCK_NAMES)
    store = app.state.logic.store
    session = store.session(s["token"])
    assert store.interactions(session.id) == [] and session.current == 1


def test_stale_repeated_and_future_submissions_are_refused(client, app):
    s = start(client, mode="play", seed=3)
    token = s["token"]
    r = submit(client, s, token, GOOD)
    assert r.status_code == 200
    again = submit(client, s, token, GOOD)  # the same submission twice (interaction 1)
    assert again.status_code == 409
    assert again.json()["accepted"] == [2] and "already submitted" in again.json()["error"]
    r = client.post(f"/api/sessions/{token}/towers", json={"interaction": 7, "tower": GOOD})
    assert r.status_code == 409 and "not been shown" in r.json()["error"]
    r = client.post(f"/api/sessions/{token}/towers", json={"interaction": "2", "tower": GOOD})
    assert r.status_code == 422 and r.json()["field"] == "interaction"
    r = client.post(f"/api/sessions/{token}/towers", json={"interaction": 2, "tower": GOOD, "extra": 1})
    assert r.status_code == 422 and r.json()["accepted"] == ["interaction", "tower"]
    store = app.state.logic.store
    assert [row["interaction"] for row in store.interactions(store.session(token).id)] == [1]


def test_simultaneous_submissions_store_one_tower(client, app):
    s = start(client, mode="play", seed=4)
    token = s["token"]
    results = []
    barrier = threading.Barrier(4)

    def go():
        barrier.wait()
        results.append(submit(client, s, token, GOOD).status_code)

    threads = [threading.Thread(target=go) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(results) == [200, 409, 409, 409]
    store = app.state.logic.store
    assert len(store.interactions(store.session(token).id)) == 1


def test_the_database_refuses_a_second_row_for_one_interaction(client, app):
    s = start(client, mode="play", seed=6)
    submit(client, s, s["token"], GOOD)
    store = app.state.logic.store
    session = store.session(s["token"])
    with sqlite3.connect(store.path) as db, pytest.raises(sqlite3.IntegrityError):
        db.execute("INSERT INTO interactions (session_id, interaction, distances, tower, reward, shown_at, "
                   "submitted_at) VALUES (?, 1, '[]', '[]', 0, '', '')", (session.id,))


def test_sessions_cannot_see_each_other(client):
    a, b = start(client, mode="play", seed=7), start(client, mode="play", seed=8)
    assert a["token"] != b["token"] and len(a["token"]) >= 32
    submit(client, a, a["token"], GOOD)
    assert client.get(f"/api/sessions/{b['token']}").json()["built"] == 0
    # Nothing lists sessions.
    assert client.get("/api/sessions").status_code in (404, 405)


# ----------------------------------------------------------------- export
def test_export_csv_has_the_documented_columns(client, app, tmp_path):
    from rili.cli import main

    s = start(client, mode="study", participant="P-export", condition="transfer", interactions=2,
              dynamics="ends-in")
    towers = []
    for _ in range(2):
        towers.append(person_tower(s))
        s = submit(client, s, s["token"], towers[-1]).json() | {"token": s["token"]}
    out = tmp_path / "results.csv"
    assert main(["app", "export", "--db", str(app.state.logic.store.path), "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert tuple(rows[0]) == EXPORT_COLUMNS
    mine = [r for r in rows if r["participant"] == "P-export"]
    assert [r["interaction"] for r in mine] == ["1", "2"]
    assert [r["tower"] for r in mine] == [" ".join(t) for t in towers]
    for r in mine:
        blocks = [BLOCK_NAMES.index(b) for b in r["tower"].split()]
        assert float(r["reward"]) == tower_reward(blocks, (0, 1, 2, 3))
        assert r["condition"] == "transfer" and r["dynamics"] == "ends-in" and r["mode"] == "study"
        assert r["target"] == "yellow red green purple" and r["explored"] in ("0", "1")
        assert float(r["build_seconds"]) >= 0
    assert main(["app", "export", "--db", str(tmp_path / "none.sqlite"), "--out", str(out)]) == 2


def test_cli_refuses_bad_arguments(capsys, tmp_path):
    from rili.cli import main

    assert main(["app", "--agent", "lili", "--db", str(tmp_path / "x.sqlite")]) == 2
    assert "accepted: transfer, sili, rili" in capsys.readouterr().err
    assert main(["app", "--port", "0", "--db", str(tmp_path / "x.sqlite")]) == 2
    assert main(["app", "--model", str(tmp_path), "--db", str(tmp_path / "x.sqlite")]) == 2
    assert "holds no Tower model" in capsys.readouterr().err


def test_store_refuses_a_file_that_is_not_a_database(tmp_path):
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"not a database at all" * 100)
    with pytest.raises(ValueError, match="not a usable SQLite database"):
        Store(bad)


# -------------------------------------------------- the real server, restarted
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``rili app`` in a subprocess on 127.0.0.1."""

    def __init__(self, db: Path, port: int) -> None:
        self.db, self.port, self.url = db, port, f"http://127.0.0.1:{port}"
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen([sys.executable, "-m", "rili.cli", "app", "--db", str(db), "--port", str(port)],
                                     cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        import httpx

        deadline = time.time() + 180
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the server exited: {self.proc.stdout.read()}")
            try:
                httpx.get(f"{self.url}/api/config", timeout=2).raise_for_status()
                return
            except httpx.HTTPError:
                time.sleep(0.5)
        self.kill()
        raise RuntimeError("the server did not come up within 180 s")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)  # no clean shutdown: as if the machine died
            self.proc.wait(timeout=30)


@pytest.mark.slow
def test_a_killed_server_continues_every_session_where_it_was(tmp_path, client):
    import httpx

    db = tmp_path / "study.sqlite"
    server = Server(db, free_port())
    try:
        s = httpx.post(f"{server.url}/api/sessions", json={"mode": "study", "participant": "P-restart",
                                                           "condition": "transfer", "interactions": 6,
                                                           "seed": 11}).json()
        token = s["token"]
        shown = [s["blocks"]]
        for _ in range(3):
            s = httpx.post(f"{server.url}/api/sessions/{token}/towers",
                           json={"interaction": s["interaction"], "tower": person_tower(s)}, timeout=60).json()
            shown.append(s["blocks"])
    finally:
        server.kill()

    server = Server(db, free_port())
    try:
        s = httpx.get(f"{server.url}/api/sessions/{token}").json()
        assert s["interaction"] == 4 and s["built"] == 3 and s["blocks"] == shown[3]  # the same table as before
        stale = httpx.post(f"{server.url}/api/sessions/{token}/towers", json={"interaction": 3, "tower": GOOD})
        assert stale.status_code == 409
        while not s["finished"]:
            s = httpx.post(f"{server.url}/api/sessions/{token}/towers",
                           json={"interaction": s["interaction"], "tower": person_tower(s)}, timeout=60).json()
            if s["blocks"]:
                shown.append(s["blocks"])
    finally:
        server.kill()

    store = Store(db)
    session = store.session(token)
    rows = store.interactions(session.id)
    assert [r["interaction"] for r in rows] == [1, 2, 3, 4, 5, 6] and session.finished
    assert [r["distances"] for r in rows] == [[b["distance"] for b in blocks] for blocks in shown]
    # The killed-and-restarted session is the session that never stopped (same seed, same person).
    ref = start(client, mode="play", condition="transfer", seed=11)
    for row in rows:
        assert [b["distance"] for b in ref["blocks"]] == row["distances"]
        out = submit(client, ref, ref["token"], person_tower(ref)).json()
        assert out["submitted"]["reward"] == row["reward"]
        ref = out | {"token": ref["token"]}


# ------------------------------------------------------ a real headless browser
def browser_ready() -> str | None:
    """None if the end-to-end test can run; else why not (only a missing chromium skips it)."""
    if not Path(CHROMIUM).exists():
        return f"no chromium at {CHROMIUM} (install it with scripts/install_browser.sh, as root)"
    return None


@pytest.mark.slow
@pytest.mark.skipif(browser_ready() is not None, reason=str(browser_ready()))
def test_a_person_builds_towers_in_a_real_browser(tmp_path):
    node = shutil.which("node")
    assert node, "chromium is here but node is not: run scripts/install_browser.sh"
    assert (E2E_DIR / "node_modules" / "playwright-core").is_dir(), \
        "chromium is here but playwright-core is not: run scripts/install_browser.sh (npm install in tests/e2e)"
    db = tmp_path / "e2e.sqlite"
    screenshot = ROOT / "docs" / "img" / "app.png"
    screenshot.parent.mkdir(parents=True, exist_ok=True)
    server = Server(db, free_port())
    try:
        run = subprocess.run([node, str(E2E_DIR / "build_towers.mjs"), server.url, str(screenshot)],
                             cwd=E2E_DIR, capture_output=True, text=True, timeout=300)
    finally:
        server.kill()
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(run.stdout.strip().splitlines()[-1])
    store = Store(db)
    with sqlite3.connect(db) as raw:
        sessions = raw.execute("SELECT token, mode, participant, planned, finished_at FROM sessions "
                               "ORDER BY id").fetchall()
    assert [(m, p, n) for _, m, p, n, _ in sessions] == [("play", "guest", None), ("study", "P-e2e", 3)]
    play, study = (store.session(row[0]) for row in sessions)
    played = store.interactions(play.id)
    assert [r["tower"] for r in played] == report["play_towers"]
    assert [r["reward"] for r in played] == report["play_rewards"]  # what the plot showed
    assert [r["tower"] for r in store.interactions(study.id)] == report["study_towers"] and study.finished
    assert report["thanks"] and screenshot.stat().st_size > 10_000
