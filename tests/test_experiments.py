"""The experiments: statistics against worked examples, the planner, and each experiment end to end."""

from __future__ import annotations

import json
import pickle
import re

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from rili.demo import stand_still_costs
from rili.experiments import experiment_status, run_experiment, stats
from rili.experiments.budgets import BUDGETS, PlannerSettings


# ------------------------------------------------------------------ statistics
def _long(table: dict[str, list[float]], subject: str = "s", within: str = "c") -> pd.DataFrame:
    return pd.DataFrame([{subject: i, within: level, "y": v} for level, values in table.items()
                         for i, v in enumerate(values)])


def test_rm_anova_matches_a_hand_computed_example():
    # Subjects (1,2,3), (2,4,6), (3,3,6) in conditions a, b, c. By hand: grand mean 10/3;
    # SS_cond = 3 * ((2-10/3)^2 + (3-10/3)^2 + (5-10/3)^2) = 14; SS_subj = 8; SS_total = 24;
    # SS_error = 2 on (2)(2) = 4 df; F = (14/2) / (2/4) = 14; partial eta^2 = 14/16.
    data = _long({"a": [1, 2, 3], "b": [2, 4, 3], "c": [3, 6, 6]})
    result = stats.rm_anova(data, "y", "s", "c")
    e = result.effect("c")
    assert (e.df1, e.df2) == (2, 4)
    assert e.F == pytest.approx(14.0)
    assert e.partial_eta_sq == pytest.approx(0.875)
    assert e.p == pytest.approx(sps.f.sf(14.0, 2, 4))
    assert "AnovaRM" in result.engine  # statsmodels agreed


def test_rm_anova_with_two_levels_is_the_paired_t_test_squared():
    rng = np.random.default_rng(0)
    x = rng.normal(0, 1, 12)
    y = x + rng.normal(0.5, 1, 12)
    e = stats.rm_anova(_long({"x": list(x), "y": list(y)}), "y", "s", "c").effect("c")
    t, p = sps.ttest_rel(x, y)
    assert e.F == pytest.approx(t**2)
    assert e.p == pytest.approx(p)


def test_rm_anova_rejects_unbalanced_data():
    data = _long({"a": [1, 2, 3], "b": [2, 4, 3]}).iloc[:-1]
    with pytest.raises(ValueError, match="unbalanced"):
        stats.rm_anova(data, "y", "s", "c")


def test_oneway_anova_matches_scipy():
    groups = {"a": [1.0, 2.0, 4.0, 3.0], "b": [5.0, 6.0, 5.5], "c": [2.0, 2.5, 3.0, 3.5, 2.2]}
    data = pd.DataFrame([{"g": g, "y": v} for g, vs in groups.items() for v in vs])
    e = stats.oneway_anova(data, "y", "g").effect("g")
    F, p = sps.f_oneway(*groups.values())
    assert e.F == pytest.approx(F)
    assert e.p == pytest.approx(p)
    assert (e.df1, e.df2) == (2, 9)


def test_mixed_anova_with_two_within_levels_reduces_to_one_way_anovas():
    # With two within levels: the between effect is the one-way ANOVA of subject means, the
    # interaction the one-way ANOVA of the difference scores, and the within effect is
    # N * mean(d)^2 / 2 over the pooled within-group variance of d / 2.
    rng = np.random.default_rng(1)
    rows, diffs, means, group_of = [], {}, {}, {}
    for g, (shift, gain) in enumerate([(0, 1), (2, 0), (1, 3)]):
        for j in range(5):
            sid = f"{g}-{j}"
            a = shift + rng.normal()
            b = a + gain + rng.normal()
            rows += [{"s": sid, "grp": g, "c": "a", "y": a}, {"s": sid, "grp": g, "c": "b", "y": b}]
            diffs[sid], means[sid], group_of[sid] = b - a, (a + b) / 2, g
    data = pd.DataFrame(rows)
    result = stats.mixed_anova(data, "y", "s", "c", "grp")
    by_group = lambda values: [[values[s] for s in values if group_of[s] == g] for g in range(3)]  # noqa: E731
    F_between, _ = sps.f_oneway(*by_group(means))
    F_inter, _ = sps.f_oneway(*by_group(diffs))
    assert result.effect("grp").F == pytest.approx(F_between)
    assert result.effect("grp:c").F == pytest.approx(F_inter)
    d = np.array(list(diffs.values()))
    pooled = sum(((np.array(v) - np.mean(v)) ** 2).sum() for v in by_group(diffs)) / (15 - 3)
    assert result.effect("c").F == pytest.approx(len(d) * d.mean() ** 2 / pooled)
    assert (result.effect("c").df1, result.effect("c").df2) == (1, 12)


def test_holm_matches_statsmodels():
    from statsmodels.stats.multitest import multipletests

    p = [0.01, 0.04, 0.03, 0.2, 0.001]
    assert stats.holm(p) == pytest.approx(list(multipletests(p, method="holm")[1]))


def test_pairwise_paired_t_tests():
    data = _long({"a": [1, 2, 3, 4], "b": [2, 4, 3, 6], "c": [3, 6, 6, 7]})
    comparisons = stats.pairwise_paired(data, "y", "s", "c")
    assert [(c.a, c.b) for c in comparisons] == [("a", "b"), ("a", "c"), ("b", "c")]
    t, p = sps.ttest_rel([1, 2, 3, 4], [2, 4, 3, 6])
    assert comparisons[0].t == pytest.approx(t) and comparisons[0].p == pytest.approx(p)
    assert [c.p_holm for c in comparisons] == pytest.approx(stats.holm([c.p for c in comparisons]))
    assert "| a | b |" in stats.posthoc_markdown(comparisons)


# --------------------------------------------------------------------- planner
def test_planner_chases_a_partner_as_well_as_a_hand_made_policy():
    """On Circle's Dynamics 3 (no influence possible) the best policy is a chase at full speed."""
    import rili.envs
    from rili.experiments.planner import plan_costs

    env = rili.envs.make("circle", partners=["dynamics3"], switch_prob=0.0)
    env.reset(seed=12345)
    greedy = []
    for i in range(3):
        if i:
            env.reset()
        target, position, cost = env.strategy_vector(env.strategy), np.array(env.start), 0.0
        for _ in range(env.horizon):
            action = np.clip(target - position, -env.max_move, env.max_move)
            position = position + action
            cost -= env.step(action)[1]
        greedy.append(cost)
    settings = PlannerSettings(grid=5, sweeps=2, blocks=(1,), iterations=0, lookahead=1, interactions=3)
    planned = plan_costs("circle", "dynamics3", settings, seed=12345)
    assert np.mean(planned) <= 1.1 * np.mean(greedy) + 5


def test_planner_influences_circle_dynamics2():
    """Dynamics 2 stays put when the ego ends outside the circle: the planner learns nothing but
    still beats the greedy chase by keeping the partner where it is."""
    from rili.experiments.planner import plan_costs

    settings = PlannerSettings(grid=5, sweeps=2, blocks=(1,), iterations=0, lookahead=2, interactions=4)
    costs = plan_costs("circle", "dynamics2", settings, seed=12345)
    assert np.mean(costs[1:]) < 200  # the greedy chase costs about 230 on this stream


# ------------------------------------------------------------------ user study
def test_simulated_participant_keeps_its_rule_and_sometimes_slips():
    from rili.envs.tower import FILL_ORDERS
    from rili.experiments.user_study import SimulatedParticipant, participants

    steady = SimulatedParticipant(FILL_ORDERS["top-down"], 0.0)
    rng = np.random.default_rng(0)
    assert steady(None, None, rng) == FILL_ORDERS["top-down"]
    assert all(steady(FILL_ORDERS["top-down"], None, rng) == FILL_ORDERS["top-down"] for _ in range(50))
    slippy = SimulatedParticipant(FILL_ORDERS["ends-in"], 0.5)
    orders = [slippy(FILL_ORDERS["ends-in"], None, rng) for _ in range(200)]
    slips = sum(o != FILL_ORDERS["ends-in"] for o in orders)
    assert 60 < slips < 140 and all(sorted(o) == [0, 1, 2, 3] for o in orders)
    assert pickle.loads(pickle.dumps(slippy)) == slippy
    people = participants(6)
    assert len(people) == 18 and [p["group"] for p in people[::6]] == ["top-down", "middle-out", "ends-in"]
    assert all(0 <= p["slip"] <= 0.05 for p in people)


def test_study_columns_are_the_apps_export_columns():
    from rili.experiments.user_study import STUDY_COLUMNS

    from rili.app import store

    assert STUDY_COLUMNS == store.EXPORT_COLUMNS


def test_simulated_study_rows_are_the_apps_export_rows_value_for_value(tmp_path):
    """A simulated session's rows are, value for value, what the app exports for the same towers
    built from the same arrangements (all but the columns only a real session has)."""
    from rili.app.store import Store
    from rili.envs.tower import BLOCK_NAMES
    from rili.experiments.runs import TrainSpec
    from rili.experiments.user_study import SessionTask, participants
    from rili.runs import train

    smoke = BUDGETS["smoke"]
    train(TrainSpec("tower", "rili", 0, 12, {"switch_prob": 0.01}, dict(smoke.agent), 6), tmp_path / "run")
    person = participants(1)[2]
    rows = SessionTask("transfer", str(tmp_path / "run"), person, 5, str(tmp_path), {"bank_size": 4})()
    assert len(rows) == 5 and rows[0]["mode"] == "simulated"
    shown = lambda row: [float(row[f"distance_{n}"]) for n in BLOCK_NAMES]  # noqa: E731
    store = Store(tmp_path / "app.sqlite")
    store.create_session(token="t", participant=person["id"], condition="transfer", mode="study",
                         dynamics=person["group"], planned=len(rows), seed=person["seed"], model="m",
                         model_sha256="0", target=rows[0]["target"].split(), distances=shown(rows[0]), choice=None,
                         explored=bool(rows[0]["explored"]), learner_state=b"")
    for i, row in enumerate(rows):
        last = i == len(rows) - 1
        store.record(store.session("t"), tower=row["tower"].split(), reward=float(row["reward"]),
                     next_distances=None if last else shown(rows[i + 1]), next_choice=None,
                     next_explored=None if last else bool(rows[i + 1]["explored"]), learner_state=b"")
    exported = store.export_rows()
    app_only = {"mode", "session", "shown_at", "submitted_at", "build_seconds"}
    assert len(exported) == len(rows)
    for ours, theirs in zip(rows, exported):
        assert {k: v for k, v in ours.items() if k not in app_only} == {k: v for k, v in theirs.items()
                                                                        if k not in app_only}


def _app_like_export(between: bool) -> pd.DataFrame:
    """A made-up app export: 2 groups x 3 people, 8 towers each; transfer improves, sili does not."""
    rng = np.random.default_rng(3)
    rows = []
    for g, group in enumerate(["top-down", "ends-in"]):
        for j in range(3):
            person = f"P{g}{j}"
            conditions = [("transfer", "sili")[j % 2]] if between else ["transfer", "sili"]
            for condition in conditions:
                for i in range(1, 9):
                    good = condition == "transfer" and i > 3
                    reward = -200.0 * rng.integers(0, 2 if good else 5)
                    rows.append({"participant": person, "condition": condition, "dynamics": group,
                                 "mode": "study", "interaction": i, "reward": reward,
                                 "tower": "yellow red green purple"})
    return pd.DataFrame(rows)


def test_study_analysis_reads_the_apps_columns(tmp_path):
    from rili.experiments.user_study import analyse_csv

    path = tmp_path / "export.csv"
    _app_like_export(between=False).to_csv(path, index=False)
    text = analyse_csv(path)
    assert "mixed, participant means of the last 5" in text and "group:condition" in text
    assert "RILI-Transfer against SILI per group" in text
    path2 = tmp_path / "between.csv"
    _app_like_export(between=True).to_csv(path2, index=False)
    assert "two-way between subjects" in analyse_csv(path2)


def test_study_analysis_names_missing_columns():
    from rili.experiments.user_study import analyse

    with pytest.raises(ValueError, match="reward"):
        analyse(pd.DataFrame({"participant": ["a"], "condition": ["sili"], "dynamics": ["x"], "interaction": [1]}))


# --------------------------------------------------------------- checkpointing
def test_a_run_directory_refuses_another_training(tmp_path):
    from rili.experiments.runs import TrainSpec, TrainTask

    smoke = BUDGETS["smoke"]
    spec = TrainSpec("circle", "sac", 0, 8, {"switch_prob": 0.01}, dict(smoke.agent), 4, ("dynamics1",), 2)
    first = TrainTask(spec, str(tmp_path))()
    assert len(first["costs"]["dynamics1"]) == 2
    again = TrainTask(spec, str(tmp_path))()
    assert again["skipped"] and again["costs"] == first["costs"]
    other = TrainSpec("circle", "sac", 0, 8, {"switch_prob": 0.01}, {**smoke.agent, "hidden": 8}, 4, ("dynamics1",), 2)
    with pytest.raises(ValueError, match="another training"):
        TrainTask(other, str(tmp_path))()
    # The status reads the same folder without training: the first is done, the other is named as not there.
    from rili.experiments.status import training_status

    (done,), (clash,) = training_status([spec], tmp_path), training_status([other], tmp_path)
    assert (done.logged, done.trained, done.evaluated, done.problem) == (8, 1, 1, None)
    assert clash.trained == 0 and "another training" in clash.problem


# ------------------------------------------------------------------ end to end
# The tests below read one another's outputs in smoke_dir: one xdist worker runs them all, in order.
SHARES_SMOKE_DIR = pytest.mark.xdist_group("experiments_smoke_dir")


@pytest.fixture(scope="module")
def smoke_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("experiments")


@pytest.mark.slow
@SHARES_SMOKE_DIR
def test_changing_partners_end_to_end(smoke_dir):
    from rili.experiments.changing_partners import DYNAMICS, METHODS, analyse_csv

    out = smoke_dir / "changing-partners"
    before = experiment_status("changing-partners", budget="smoke", out=out)
    assert "(0%), 0 of" in before and not out.exists()  # and it made nothing
    paths = run_experiment("changing-partners", budget="smoke", out=out)
    after = experiment_status("changing-partners", budget="smoke", out=out)
    assert "(100%)" in after and after.count("1 trained, 1 evaluated") == 3 * len(METHODS), after
    for name in ("changing-partners.csv", "changing-partners.png", "changing-partners.pdf", "stats.md",
                 "upper-bound.csv"):
        assert (out / name).stat().st_size > 0, name
    frame = pd.read_csv(paths["csv"])
    smoke = BUDGETS["smoke"]
    counts = frame.groupby(["env", "method", "dynamics", "seed"]).size()
    assert len(counts) == 3 * len(METHODS) * len(DYNAMICS) * smoke.seeds
    for (env, *_), n in counts.items():
        assert n == smoke.eval_interactions[env]
    # The values, not only their shape: finite; the planner, which knows the dynamics, below never moving on Circle
    # and Driving; no method above a few times never moving (an agent whose actions or costs blew up would be).
    bound = pd.read_csv(out / "upper-bound.csv")
    assert np.isfinite(frame["cost"]).all() and np.isfinite(bound["cost"]).all()
    for env in ("circle", "driving"):
        still = np.mean(list(stand_still_costs(env, interactions=smoke.eval_interactions[env]).values()))
        assert bound[bound["env"] == env]["cost"].mean() < still, env
        assert frame[frame["env"] == env].groupby("method")["cost"].mean().max() < 3 * still, env
    text = analyse_csv(out / "changing-partners.csv", out / "upper-bound.csv")
    assert "average: RM, subjects = slots" in text and "upper bound" in text
    assert "partial eta^2" in (out / "stats.md").read_text()
    assert "## Average cost per seed" in (out / "stats.md").read_text() and "probe R²" in (out / "stats.md").read_text()

    # A rerun trains nothing again: the checkpoints stay as they were, and the CPU time stated is the trainings' own.
    cpu = re.compile(r"CPU time of the results.*: training [0-9.]+ h \(([0-9]+) s\)")
    first = cpu.search((out / "stats.md").read_text())
    checkpoint = smoke_dir / "runs" / "circle-rili-default-s0" / "checkpoint.pt"
    before = checkpoint.stat().st_mtime_ns
    run_experiment("changing-partners", budget="smoke", out=out)
    assert checkpoint.stat().st_mtime_ns == before
    again = cpu.search((out / "stats.md").read_text())
    assert first and again and again.group(1) == first.group(1) and int(first.group(1)) > 0


@pytest.mark.slow
@SHARES_SMOKE_DIR
def test_new_partner_end_to_end(smoke_dir):
    from rili.experiments.new_partner import METHODS, analyse_csv

    out = smoke_dir / "new-partner"
    # --env circle first: its report covers Circle alone, and the full run after it adapts Circle again nowhere
    circle = run_experiment("new-partner", budget="smoke", out=out, envs=["circle"])
    assert set(pd.read_csv(circle["csv"])["env"]) == {"circle"}
    circle_runs = len(METHODS) * BUDGETS["smoke"].adapt_runs
    assert (f"adaptation runs: {circle_runs} of {circle_runs} done"
            in experiment_status("new-partner", budget="smoke", out=out, envs=["circle"]))
    done = sorted((out / "adapt").glob("circle-*/done.json"))
    stamps = [path.stat().st_mtime_ns for path in done]
    paths = run_experiment("new-partner", budget="smoke", out=out)
    assert len(done) == circle_runs and [path.stat().st_mtime_ns for path in done] == stamps
    for name in ("new-partner.csv", "new-partner.png", "new-partner.pdf", "stats.md"):
        assert (out / name).stat().st_size > 0, name
    frame = pd.read_csv(paths["csv"])
    smoke = BUDGETS["smoke"]
    counts = frame.groupby(["env", "method", "run"]).size()
    assert len(counts) == 3 * len(METHODS) * smoke.adapt_runs
    assert (counts == smoke.adapt_interactions).all()
    assert np.isfinite(frame["reward"]).all()
    for env in ("circle", "driving"):  # rewards are costs' negatives: never above 0, never far below never moving
        still = np.mean(list(stand_still_costs(env, interactions=10, partners=["new"]).values()))
        rewards = frame[frame["env"] == env]["reward"]
        assert (rewards <= 0).all() and rewards.mean() > -3 * still, env
    report = analyse_csv(paths["csv"])
    assert "One-way ANOVA across methods" in report and "| within 10% at | stays from |" in report
    runs = 3 * len(METHODS) * smoke.adapt_runs
    assert f"adaptation runs: {runs} of {runs} done" in experiment_status("new-partner", budget="smoke", out=out)
    assert f"adaptation runs: 0 of {runs} done" in experiment_status("new-partner", budget="smoke",
                                                                     out=smoke_dir / "elsewhere")


@pytest.mark.slow
@SHARES_SMOKE_DIR
def test_the_transfer_options_benchmark_repeats_the_experiments_transfer_runs(smoke_dir):
    """benchmarks/transfer_options.py reuses experiment 2's agent and, with the budget's own options, repeats the
    experiment's RILI-Transfer runs exactly; a --set option changes them."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    out = smoke_dir / "new-partner"
    paths = run_experiment("new-partner", budget="smoke", out=out)  # reuses the test above's results if it ran
    frame = pd.read_csv(paths["csv"])
    transfer = frame[(frame.env == "circle") & (frame.method == "transfer")]
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "transfer_options.py"

    def benchmark(*options: str) -> dict:
        command = [sys.executable, str(script), "circle", "--budget", "smoke", "--runs-dir", str(smoke_dir / "runs")]
        done = subprocess.run(command + (["--set", *options] if options else []), check=True, capture_output=True,
                              text=True, timeout=600)
        return json.loads(done.stdout.strip().splitlines()[-1])

    same = benchmark()
    assert same["runs"] == BUDGETS["smoke"].adapt_runs and same["options"] == BUDGETS["smoke"].transfer
    assert same["all"] == pytest.approx(transfer.groupby("interaction").reward.mean().mean(), abs=0.06)
    smaller = benchmark("bank_size=3")  # smoke's own: 5
    assert smaller["options"]["bank_size"] == 3 and smaller["all"] != same["all"]


def test_within_tolerance_finds_where_the_running_mean_reaches_and_stays_near_the_end():
    from rili.experiments.new_partner import within_tolerance

    # -1000 for 40 interactions, then -500: the 10-interaction mean is -550 (within 10 %) at 49, with one -1000
    # left in its window, and stays.
    assert within_tolerance(np.r_[np.full(40, -1000.0), np.full(60, -500.0)], late=20) == (49, 49)
    # Flat from the start: at the first full window.
    assert within_tolerance(np.full(30, -100.0), late=5) == (10, 10)
    # Inside for a while, out again, then in: it first reaches at 10, and stays from 59.
    dip = np.r_[np.full(30, -500.0), np.full(20, -1000.0), np.full(50, -500.0)]
    assert within_tolerance(dip, late=20) == (10, 59)
    # Far from its end until the end (a jump in the last interactions): never.
    assert within_tolerance(np.r_[np.full(95, -1000.0), np.full(5, -100.0)], late=5) == (None, None)


def test_training_cpu_time_counts_a_population_once_and_every_session_of_a_resumed_run(tmp_path):
    from rili.experiments.runs import training_cpu_seconds

    def log(name, seconds):
        run = tmp_path / name
        run.mkdir()
        rows = "".join(f"{i + 1},p,1.0,{s},,,,,\n" for i, s in enumerate(seconds))
        (run / "progress.csv").write_text("interaction,partner,cost,seconds,decoder_loss,critic_loss,actor_loss,"
                                          "alpha,latent_r2\n" + rows)
        return run

    alone = log("circle-rili-default-s0", [1.0, 2.0, 3.0])  # 6 s, one session or several: the log holds them all
    members = [log(f"circle-sac-default-s{k}", [4.0, 4.0]) for k in range(2)]  # each logs the population's 8 s
    manifest = tmp_path / "populations" / "circle-sac-default-s0-1" / "population.json"
    manifest.parent.mkdir(parents=True)
    manifest.write_text(json.dumps({"members": [f"../../{m.name}" for m in members]}))
    (tmp_path / "killed-before-its-first-row").mkdir()
    assert training_cpu_seconds([alone, *members, tmp_path / "killed-before-its-first-row"]) == pytest.approx(14.0)
    assert training_cpu_seconds([alone]) == pytest.approx(6.0)


def test_seed_summary_gives_each_seeds_average_and_the_probe_at_the_end_of_training(tmp_path):
    from rili.experiments.changing_partners import final_probe_r2, seed_summary
    from rili.logs import COLUMNS

    # Seed s of RILI costs 10 (s + 1) on dynamics1 and 30 (s + 1) on dynamics2: its average 20 (s + 1).
    frame = pd.DataFrame([{"env": "circle", "method": method, "dynamics": dyn, "seed": s, "interaction": i,
                           "cost": (10 if dyn == "dynamics1" else 30) * (s + 1) * (2 if method == "sac" else 1)}
                          for method in ("sac", "rili") for dyn in ("dynamics1", "dynamics2") for s in range(3)
                          for i in (1, 2)])
    run = tmp_path / "circle-rili-default-s0"
    run.mkdir()
    rows = [dict.fromkeys(COLUMNS, "") | {"interaction": i, "partner": "dynamics1", "cost": 1.0} for i in (99, 100, 101)]
    rows[1]["latent_r2"], rows[0]["latent_r2"] = 0.75, 0.25  # logged at 99 and 100, not at 101: the last is 0.75
    pd.DataFrame(rows, columns=COLUMNS).to_csv(run / "progress.csv", index=False)
    assert final_probe_r2(run) == 0.75
    assert np.isnan(final_probe_r2(tmp_path / "missing"))
    text = seed_summary(frame, {("circle", "rili"): [0.75, 0.5, float("nan")], ("circle", "sac"): [float("nan")] * 3})
    assert "| circle | RILI | 3 | 40.0 | 40.0 | 20.0 to 60.0 | 0.62 (0.50 to 0.75) |" in text
    assert "| circle | SAC | 3 | 80.0 | 80.0 | 40.0 to 120.0 | — |" in text
    assert "probe R²" not in seed_summary(frame)


def test_converged_at_finds_where_the_running_mean_has_covered_90_percent_of_its_way():
    from rili.experiments.new_partner import converged_at

    # -1000 for 10 interactions, -900 for 30, then -100: the way is 900, so 90 % is -190; the 10-interaction mean is
    # -180 with one -900 left in its window, at 49, and stays. (A window of one start value and nine end values
    # covers exactly 90 %: the curves here avoid that tie.)
    assert converged_at(np.r_[np.full(10, -1000.0), np.full(30, -900.0), np.full(460, -100.0)]) == (49, 49)
    # An end near zero, where "within 10 % of the end" is a band of +-0.05: the share is measured all the same.
    assert converged_at(np.r_[np.full(10, -50.0), np.full(10, -45.0), np.full(480, -0.5)]) == (29, 29)
    # Better early, worse again (a dip after 110), recovering at 310: 85 % first at 19, for good from 317.
    curve = np.r_[np.full(10, -1000.0), np.full(100, -100.0), np.full(200, -500.0), np.full(200, -100.0)]
    assert converged_at(curve, share=0.85) == (19, 317)
    # Worse again in the last 10 interactions (the end, the last 100's mean, is -180): reached at 19, not for good.
    # A curve that ends where it starts has no way to cover.
    assert converged_at(np.r_[np.full(10, -1000.0), np.full(480, -100.0), np.full(10, -900.0)]) == (19, None)
    assert converged_at(np.full(200, -7.0)) == (None, None)


def test_each_run_converged_gives_the_median_and_range_of_the_runs_own_points():
    from rili.experiments.new_partner import each_run_converged

    def settling_at(k):  # -1000, then -100 from interaction k + 1: 90 % of the way first at k + 9
        return np.r_[np.full(k, -1000.0), np.full(500 - k, -100.0)]

    # Points 20, 40, 110: the median is the middle run's, not the mean curve's (which waits for the slowest).
    assert each_run_converged(np.stack([settling_at(11), settling_at(31), settling_at(101)])) == "40 (20-110)"
    assert each_run_converged(np.stack([settling_at(11), settling_at(31)])) == "30 (20-40)"
    # A run that never covers its way is later than every other: half of the runs never, the median never.
    assert each_run_converged(np.stack([settling_at(11), np.full(500, -7.0)])) == "never (20-never)"


@pytest.mark.slow
@SHARES_SMOKE_DIR
def test_user_study_end_to_end(smoke_dir):
    from rili.experiments.user_study import STUDY_COLUMNS, analyse_csv

    out = smoke_dir / "user-study"
    paths = run_experiment("user-study", budget="smoke", out=out)
    for name in ("user-study.csv", "user-study.png", "user-study.pdf", "stats.md"):
        assert (out / name).stat().st_size > 0, name
    frame = pd.read_csv(paths["csv"])
    assert tuple(frame.columns) == STUDY_COLUMNS
    smoke = BUDGETS["smoke"]
    counts = frame.groupby(["participant", "condition"]).size()
    assert len(counts) == 3 * smoke.study_per_group * 2 and (counts == smoke.study_interactions).all()
    assert set(frame["dynamics"]) == {"top-down", "middle-out", "ends-in"}
    assert set(frame["reward"]) <= {0.0, -200.0, -400.0, -600.0, -800.0}
    assert "mixed, participant means of the last 5" in analyse_csv(paths["csv"])


@pytest.mark.slow
@SHARES_SMOKE_DIR
def test_learning_curves_end_to_end(smoke_dir):
    from rili.experiments.learning_curves import marks

    out = smoke_dir / "learning-curves"
    paths = run_experiment("learning-curves", budget="smoke", out=out, envs=["circle", "tower"],
                           recipe=["paper", "default"])
    for name in ("learning-curves.csv", "learning-curves.png", "learning-curves.pdf", "stats.md"):
        assert (out / name).stat().st_size > 0, name
    frame = pd.read_csv(paths["csv"])
    smoke = BUDGETS["smoke"]
    points = marks(smoke.curve_interactions["circle"], smoke.curve_marks)
    assert sorted(set(frame["interactions"])) == points
    methods = set(zip(frame["method"], frame["recipe"]))
    assert methods == {("rili", "paper"), ("rili", "default"), ("oracle", "default")}
    assert set(frame[frame["env"] == "tower"]["partner"]) == {"bottom-up", "top-down", "middle-out-a", "middle-out-b"}
    assert np.isfinite(frame["cost"]).all()
    assert frame[frame["env"] == "tower"]["cost"].between(0, 800).all()  # 0: the tower right, 800: every block wrong
    assert (frame[frame["method"] == "oracle"]["latent_r2"] > 0.99).all()  # it is told the strategy
    assert frame[frame["method"] == "rili"]["latent_r2"].notna().all()
    assert paths["planner"]["tower"] == 0 and paths["planner"]["circle"] > 0
    assert "| circle | rili | paper |" in (out / "stats.md").read_text()
    # A rerun evaluates nothing again.
    curve = smoke_dir / "runs" / "learning-curves" / "circle-rili-paper-s0" / "curve.json"
    before = curve.stat().st_mtime_ns
    run_experiment("learning-curves", budget="smoke", out=out, envs=["circle", "tower"])
    assert curve.stat().st_mtime_ns == before
    # Reported as far as it got: asked for two seeds, the one trained is what the report holds.
    from rili.experiments.common import make_context
    from rili.experiments.learning_curves import report

    killed = smoke_dir / "runs" / "learning-curves" / "circle-rili-paper-s1"  # stopped before its log's first row
    killed.mkdir()
    (killed / "progress.csv").touch()
    partial = report(smoke, 2, make_context("learning-curves", "smoke", smoke_dir / "partial", smoke_dir / "runs"),
                     envs=["circle"])
    assert set(pd.read_csv(partial["csv"])["seed"]) == {0}

    # Two seeds train as one population: both members' curves, the population's manifest beside their runs.
    two = run_experiment("learning-curves", budget="smoke", out=smoke_dir / "two", runs=smoke_dir / "runs2",
                         envs=["circle"], recipe=["default"], seeds=2)
    frame = pd.read_csv(two["csv"])
    assert set(frame["seed"]) == {0, 1} and set(frame["interactions"]) == set(points)
    assert (smoke_dir / "runs2" / "learning-curves" / "populations" / "circle-rili-default-s0-1"
            / "population.json").exists()
    assert (smoke_dir / "runs2" / "learning-curves" / "circle-rili-default-s1" / "curve.json").exists()


@pytest.mark.slow
def test_one_methods_curve_runs_are_the_ones_the_experiment_keeps(tmp_path):
    """benchmarks/curve_runs.py trains one method's seeds as the learning-curve experiment does, into its --runs
    folder: the experiment run afterwards reports those curves and does not train or evaluate them again."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "curve_runs.py"
    done = subprocess.run([sys.executable, str(script), "circle", "oracle", "--runs", str(tmp_path / "runs"),
                           "--budget", "smoke", "--seeds", "2"], check=True, capture_output=True, text=True,
                          timeout=600)
    printed = {row["run"]: row["mean_cost"] for row in map(json.loads, done.stdout.strip().splitlines())}
    assert sorted(printed) == ["circle-oracle-default-s0", "circle-oracle-default-s1"]
    curves = {name: tmp_path / "runs" / "learning-curves" / name / "curve.json" for name in printed}
    before = {name: path.stat().st_mtime_ns for name, path in curves.items()}
    paths = run_experiment("learning-curves", budget="smoke", out=tmp_path / "out", runs=tmp_path / "runs",
                           envs=["circle"], recipe=["default"], seeds=2)
    assert {name: path.stat().st_mtime_ns for name, path in curves.items()} == before
    frame = pd.read_csv(paths["csv"])
    oracle = frame[frame["method"] == "oracle"].groupby(["seed", "interactions"])["cost"].mean()
    for seed in (0, 1):
        for mark, cost in printed[f"circle-oracle-default-s{seed}"].items():
            assert oracle[(seed, int(mark))] == pytest.approx(cost, abs=0.051)
    assert set(frame["method"]) == {"oracle", "rili"}  # the experiment trained the rest itself


def test_curves_under_two_precisions_are_compared_mark_by_mark(tmp_path):
    """curve_runs.py --precision trains as the experiment's --set precision=... does (recorded in run.json), a bad
    precision is one line, --first-seed trains the later seeds alone (Tower too, whose budget entry is 3 seeds), and
    compare_curves.py matches the two folders' runs seed by seed at every mark."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "benchmarks"
    for precision in ("float32", "bfloat16"):
        subprocess.run([sys.executable, str(root / "curve_runs.py"), "circle", "rili", "--runs",
                        str(tmp_path / precision), "--budget", "smoke", "--seeds", "2", "--precision", precision],
                       check=True, capture_output=True, text=True, timeout=600)
        run = json.loads((tmp_path / precision / "learning-curves" / "circle-rili-default-s1" / "run.json").read_text())
        assert run["config"]["precision"] == precision
    bad = subprocess.run([sys.executable, str(root / "curve_runs.py"), "circle", "rili", "--runs", str(tmp_path / "x"),
                          "--budget", "smoke", "--precision", "half"], capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and bad.stderr.strip().splitlines() == [
        "precision must be one of float32, bfloat16, auto, got 'half'"]
    more = subprocess.run([sys.executable, str(root / "curve_runs.py"), "tower", "rili", "--runs", str(tmp_path / "more"),
                           "--budget", "smoke", "--seeds", "3", "--first-seed", "2"],
                          check=True, capture_output=True, text=True, timeout=600)
    assert [json.loads(line)["run"] for line in more.stdout.strip().splitlines()] == ["tower-rili-default-s2"]
    done = subprocess.run([sys.executable, str(root / "compare_curves.py"), str(tmp_path / "float32"),
                           str(tmp_path / "bfloat16")], check=True, capture_output=True, text=True, timeout=600)
    rows = [json.loads(line) for line in done.stdout.strip().splitlines()]
    assert [(r["env"], r["method"], r["interactions"], r["seeds"]) for r in rows] == [
        ("circle", "rili", 6, [0, 1]), ("circle", "rili", 12, [0, 1])]
    for row in rows:
        low, high = min(row["reference"]), max(row["reference"])
        assert row["within_range"] == (low <= row["candidate_median"] <= high)


def test_learning_curves_refuse_a_curve_trained_under_another_configuration(tmp_path):
    """A run whose recipe has changed since (Circle's encoder, say) is an error, not its old curve reused."""
    import json
    from dataclasses import replace

    from rili.experiments.common import make_context
    from rili.experiments.learning_curves import CURVE_FILE, CurveTask, eval_settings, report, train_specs
    from rili.runs import RUN_FILE

    smoke = BUDGETS["smoke"]
    spec = next(s for s in train_specs(smoke, 1, ["circle"], ["default"]) if s.algorithm == "rili")
    run_dir = tmp_path / "runs" / "learning-curves" / spec.name
    run_dir.mkdir(parents=True)
    older = replace(spec, interactions=1, config={**spec.config, "encoder_hidden": 7})
    (run_dir / RUN_FILE).write_text(json.dumps(older.record()))
    marks = {str(m): {"costs": {"dynamics1": 1.0}, "latent_r2": 0.5} for m in range(1, spec.interactions + 1)}
    (run_dir / CURVE_FILE).write_text(json.dumps({"settings": eval_settings(spec), "marks": marks}))
    ctx = make_context("learning-curves", "smoke", tmp_path / "out", tmp_path / "runs")
    with pytest.raises(ValueError, match=f"{spec.name} holds another training \\(differs in config\\)"):
        report(smoke, 1, ctx, envs=["circle"], recipes=["default"])
    with pytest.raises(ValueError, match=r"in config\); not the one this experiment asks for: pass another --runs"):
        CurveTask((spec,), str(tmp_path / "runs"), (spec.interactions,))()
    assert json.loads((run_dir / CURVE_FILE).read_text())["marks"] == marks  # nothing lost


def test_experiments_refuse_unknown_recipes_and_misplaced_options(tmp_path):
    with pytest.raises(ValueError, match="unknown recipe 'fast'; accepted: paper, default"):
        run_experiment("learning-curves", budget="smoke", out=tmp_path, recipe=["fast"])
    with pytest.raises(ValueError, match="one recipe"):
        run_experiment("changing-partners", budget="smoke", out=tmp_path, recipe=["paper", "default"])
    with pytest.raises(ValueError, match="changing-partners runs on circle, driving, robot .* not on 'tower'"):
        run_experiment("changing-partners", budget="smoke", out=tmp_path, envs=["circle", "tower"])
    with pytest.raises(ValueError, match="--env is not for user-study"):
        run_experiment("user-study", budget="smoke", out=tmp_path, envs=["tower"])
    assert not any(tmp_path.iterdir())  # refused before anything was made
    with pytest.raises(ValueError, match="unknown environment 'chess'"):
        run_experiment("learning-curves", budget="smoke", out=tmp_path, envs=["chess"])


@pytest.mark.slow
def test_ray_with_two_local_workers_gives_the_in_process_results(tmp_path):
    pytest.importorskip("ray")
    from rili.experiments.runs import TrainSpec, TrainTask, run_tasks

    smoke = BUDGETS["smoke"]
    specs = [TrainSpec("circle", algorithm, 0, 10, {"switch_prob": 0.01}, dict(smoke.agent), 5, ("dynamics1",), 3)
             for algorithm in ("sac", "rili")]
    local = run_tasks([TrainTask(s, str(tmp_path / "local")) for s in specs], jobs=1)
    remote = run_tasks([TrainTask(s, str(tmp_path / "ray")) for s in specs], jobs=2)
    assert [r["costs"] for r in remote] == [r["costs"] for r in local]
    assert all((tmp_path / "ray" / s.name / "checkpoint.pt").exists() for s in specs)


@pytest.mark.slow
def test_experiment_trainings_run_as_populations_with_the_costs_of_trainings_alone(tmp_path):
    from rili.experiments.runs import PopulationTask, TrainSpec, TrainTask, run_trainings, training_tasks

    smoke = BUDGETS["smoke"]
    specs = [TrainSpec("circle", algorithm, seed, 10, {"switch_prob": 0.01}, dict(smoke.agent), 5, ("dynamics1",), 3)
             for algorithm in ("sac", "rili") for seed in (0, 1, 2)]
    tasks = training_tasks(specs, tmp_path / "pop", population_size=2)
    assert [type(t) for t in tasks] == [PopulationTask, TrainTask, PopulationTask, TrainTask]
    assert all(isinstance(t, TrainTask) for t in training_tasks(specs, tmp_path, population_size=1))
    with pytest.raises(ValueError, match="--population-size must be at least 1"):
        training_tasks(specs, tmp_path, population_size=0)
    together, _ = run_trainings(specs, tmp_path / "pop")
    alone, _ = run_trainings(specs, tmp_path / "alone", population_size=1)
    for a, b in zip(together, alone):
        assert a["name"] == b["name"] and a["run_dir"].endswith(a["name"])
        np.testing.assert_allclose(a["costs"]["dynamics1"], b["costs"]["dynamics1"], rtol=1e-3)
    assert (tmp_path / "pop" / "populations" / "circle-rili-default-s0-2" / "population.json").exists()
    # A rerun finds everything done.
    again, _ = run_trainings(specs, tmp_path / "pop")
    assert all(r["skipped"] for r in again)


def test_the_sb3_oracle_benchmark_sees_the_strategy_and_evaluates_as_rili_does():
    """benchmarks/sb3_oracle.py (Stable-Baselines3 is not needed for this): its wrapper appends t / H and the
    partner's strategy and chains interactions into one episode, and its evaluation's costs are those of the same
    actions played in rili's own environment from the evaluation's seed."""
    import importlib.util
    from pathlib import Path

    import gymnasium as gym

    import rili

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "sb3_oracle.py"
    spec = importlib.util.spec_from_file_location("sb3_oracle", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)

    env = bench.StrategyObservation(gym.make(rili.envs.env_id("circle")), per_episode=2)
    obs, info = env.reset(seed=3)
    horizon = env.horizon
    assert obs.shape == env.observation_space.shape
    np.testing.assert_allclose(obs[-len(info["strategy"]):], info["strategy"])
    action = np.full(2, 0.1, dtype=np.float32)
    ends = []
    for step in range(2 * horizon):
        obs, reward, terminated, truncated, info = env.step(action)
        assert obs[-len(info["strategy"]) - 1] == pytest.approx(env.t / horizon) and not terminated
        np.testing.assert_allclose(obs[-len(info["strategy"]):], info["strategy"])
        ends.append(truncated)
    assert ends == [False] * (2 * horizon - 1) + [True]  # one episode of two interactions

    class Constant:
        def predict(self, obs, deterministic=True):
            return action, None

    played = rili.envs.make("circle", partners=["dynamics2"], switch_prob=0.0)
    costs = []
    for i in range(3):
        played.reset(seed=bench.EVAL_SEED) if i == 0 else played.reset()
        costs.append(-sum(played.step(action)[1] for _ in range(horizon)))
    assert bench.evaluate(Constant(), "circle", "dynamics2", 3) == pytest.approx(np.mean(costs))
