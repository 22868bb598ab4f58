"""Adapting to new partners: the bank, RILI-Transfer's invariants, the three methods, the CLI."""

import copy
import csv
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from rili.agents import Agent
from rili.agents.adapt import METHODS, adapt, partner_env_kwargs
from rili.agents.bank import build_bank
from rili.agents.transfer import Transfer
from rili.cli import main
from rili.experiments.budgets import BUDGETS

# The paper's recipe: these tests' expectations were set on it (the default one is tested in test_recipes.py).
TINY = dict(hidden=16, encoder_hidden=16, decoder_hidden=16, batch_size=8, warmup=10, updates_per_step=0.1,
            buffer_size=500, recipe="paper")


@pytest.fixture(scope="module")
def tiny_agent():
    """A barely trained RILI on Circle's Dynamics 1-3: enough buffer and networks to adapt from."""
    agent = Agent("circle", "rili", seed=0, **TINY)
    agent.learn(30, progress=False)
    return agent


def circle_reward_range(env) -> tuple[float, float]:
    """The bounds of one Circle interaction's total reward, from its geometry: after step t the ego agent is within
    t x max_move x sqrt(2) of its start, the partner on the unit circle, and each step earns -100 x their distance."""
    start = float(np.linalg.norm(env.start))
    reach = [start + t * env.max_move * np.sqrt(2) for t in range(1, env.horizon + 1)]
    return -100.0 * sum(r + 1.0 for r in reach), -100.0 * sum(max(0.0, 1.0 - r) for r in reach)


def weights(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in module.state_dict().items()}


def same(a: dict, b: dict) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a)


def test_bank_holds_distinct_buffer_trajectories(tiny_agent):
    buf = tiny_agent.buffer
    bank = build_bank(buf, size=12, seed=0)
    assert len(bank) == 12
    assert len(set(bank.index.tolist())) == 12  # distinct slots
    assert all(0 <= i < len(buf) for i in bank.index)
    idx = torch.from_numpy(bank.index)
    # Each entry is the buffer's trajectory itself, not a centroid.
    assert torch.equal(bank.actions, buf.actions[idx])
    assert torch.equal(bank.next_obs, buf.next_obs[idx])
    assert torch.equal(bank.inputs, Agent.decoder_input(buf.next_obs[idx], buf.actions[idx]))
    # A bank larger than the buffer is the whole buffer.
    assert sorted(build_bank(buf, size=1000).index.tolist()) == list(range(len(buf)))
    with pytest.raises(ValueError, match="at least 1"):
        build_bank(buf, size=0)


def test_bank_is_diverse(tiny_agent):
    """k-means picks spread-out trajectories: on average farther apart than a random pick."""
    buf = tiny_agent.buffer
    points = Agent.decoder_input(buf.next_obs[: len(buf)], buf.actions[: len(buf)])
    bank = build_bank(buf, size=8, seed=0)
    spread = torch.pdist(points[torch.from_numpy(bank.index)]).mean()
    rng = np.random.default_rng(0)
    random_spread = np.mean([float(torch.pdist(points[rng.choice(len(buf), 8, replace=False)]).mean())
                             for _ in range(20)])
    assert spread > random_spread


def test_transfer_freezes_the_policy_and_adapts_the_latent_model(tiny_agent):
    before = {name: weights(getattr(tiny_agent, name)) for name in ("actor", "critic", "critic_target",
                                                                      "encoder", "decoder")}
    result = adapt(tiny_agent, "new", "transfer", interactions=8, seed=1, progress=False, bank_size=6)
    adapted = result.agent
    assert adapted is not tiny_agent
    for name in ("actor", "critic", "critic_target"):
        assert same(weights(getattr(adapted, name)), before[name]), f"{name} changed"
    for name in ("encoder", "decoder"):
        assert not same(weights(getattr(adapted, name)), before[name]), f"{name} did not adapt"
    # The caller's agent is left as it was.
    for name, w in before.items():
        assert same(weights(getattr(tiny_agent, name)), w)
    assert result.rewards.shape == (8,)
    # Each interaction executed a bank row, open loop, and the reward reported is the one the new partner's buffer
    # learned from (float32 there), within what a Circle interaction can earn (about -3 056 .. -22)
    for record in result.records:
        np.testing.assert_array_equal(record["actions"], result.transfer.plan(record["choice"]))
    np.testing.assert_allclose(result.rewards, result.transfer.buffer.rewards[:8].sum(-1).double().numpy(), rtol=1e-5)
    low, high = circle_reward_range(adapted.env)
    assert np.all((low <= result.rewards) & (result.rewards <= high)), (low, high, result.rewards)
    assert result.transfer.buffer.total == 8
    assert set(result.transfer.buffer.partner_names) == {"new"}


def test_transfer_executes_the_banks_best_trajectory(tiny_agent):
    agent = Agent("circle", "rili", seed=0, **TINY)
    agent.load_state_dict(copy.deepcopy(tiny_agent.state_dict()))
    transfer = Transfer(agent, agent.make_env(**partner_env_kwargs(agent, "new")), bank_size=10, epsilon=0.0, seed=3)
    for _ in range(6):
        # What the decoder predicts for each bank trajectory under z from the last k interactions.
        with torch.no_grad():
            z = agent.encoder(transfer.buffer.recent_history(agent.config.history).unsqueeze(0))
            predicted = agent.decoder(transfer.bank.inputs, z.expand(len(transfer.bank), -1)).sum(-1)
        record = transfer.interact()
        best = int(torch.argmax(predicted))
        assert not record["explored"]
        assert record["choice"] == best
        np.testing.assert_allclose(record["actions"], transfer.bank.actions[best].numpy(), atol=1e-6)


@pytest.mark.parametrize("refresh", [True, False])
def test_an_executed_bank_trajectory_keeps_the_states_the_new_partner_produced(refresh):
    """On Driving the state shows the partner car, so the same actions meet the new partner differently."""
    agent = Agent("driving", "rili", seed=0, **TINY)
    agent.learn(20, progress=False)
    transfer = Transfer(agent, agent.make_env(partner="new"), bank_size=6, epsilon=0.0, seed=1, refresh_bank=refresh)
    built = copy.deepcopy(transfer.bank)
    record = transfer.interact()
    row, slot = record["choice"], (transfer.buffer.total - 1) % transfer.buffer.capacity
    executed = slice(slot, slot + 1)
    observed = Agent.decoder_input(transfer.buffer.next_obs[executed], transfer.buffer.actions[executed])[0]
    others = [j for j in range(len(built)) if j != row]
    assert torch.equal(transfer.bank.inputs[others], built.inputs[others])
    assert torch.equal(transfer.bank.actions, built.actions)
    if refresh:
        assert not torch.equal(built.inputs[row], observed)  # the original partner merged elsewhere
        assert torch.equal(transfer.bank.inputs[row], observed)
        assert torch.equal(transfer.bank.next_obs[row], transfer.buffer.next_obs[slot])
    else:
        assert torch.equal(transfer.bank.inputs, built.inputs)


def test_on_circle_refreshing_the_bank_changes_nothing(tiny_agent):
    """Circle's state is the ego agent's position alone: the same actions give the same states."""
    runs = []
    for refresh in (True, False):
        agent = copy.deepcopy(tiny_agent)
        transfer = Transfer(agent, agent.make_env(partner="new"), bank_size=5, seed=2, refresh_bank=refresh)
        runs.append([transfer.interact()["reward"] for _ in range(5)])
    assert runs[0] == runs[1]


def test_remembered_rows_are_scored_by_the_reward_they_earned(tiny_agent):
    """With ``remember_rows`` a row executed with the new partner scores the mean total reward it earned there (scaled
    as the decoder's predictions are); rows never executed keep the decoder's prediction. Without it, every row does."""
    agent = copy.deepcopy(tiny_agent)
    transfer = Transfer(agent, agent.make_env(partner="new"), bank_size=5, epsilon=0.0, seed=4, remember_rows=True,
                        latent_updates=0)
    earned: dict[int, list[float]] = {}
    for _ in range(4):
        record = transfer.interact()
        earned.setdefault(record["choice"], []).append(record["reward"] * agent.reward_scale)
    z = transfer.latent({})
    predicted = transfer.predicted_rewards(z).sum(-1)
    scores = transfer.scores(z)
    for row in range(len(transfer.bank)):
        expected = np.mean(earned[row]) if row in earned else float(predicted[row])
        assert float(scores[row]) == pytest.approx(expected, rel=1e-5)
    assert transfer.row_plays.sum() == 4
    transfer.config = dataclasses.replace(transfer.config, remember_rows=False)
    assert torch.equal(transfer.scores(z), predicted)
    # By default it is on where the partners keep their rule (Tower's builders), off where they move (Circle).
    assert not Transfer(agent, agent.make_env(partner="new"), bank_size=5).remember_rows
    tower = Agent("tower", "rili", seed=0, **TINY)
    tower.learn(12, progress=False)
    assert Transfer(tower, tower.make_env(partner="ends-in"), bank_size=3).remember_rows


def test_exploration_schedule(tiny_agent):
    transfer = Transfer(tiny_agent, tiny_agent.make_env(partner="new"), bank_size=5, epsilon=0.4,
                        explore_interactions=10)
    assert transfer.epsilon_at(0) == pytest.approx(0.4)
    assert transfer.epsilon_at(5) == pytest.approx(0.2)
    assert transfer.epsilon_at(10) == 0.0 and transfer.epsilon_at(100) == 0.0
    always = Transfer(copy.deepcopy(tiny_agent), tiny_agent.make_env(partner="new"), bank_size=5, epsilon=1.0,
                      explore_interactions=1000, latent_updates=0)
    assert all(always.interact()["explored"] for _ in range(5))
    with pytest.raises(ValueError, match="epsilon"):
        Transfer(tiny_agent, tiny_agent.make_env(partner="new"), epsilon=1.5)
    with pytest.raises(ValueError, match="remember_rows must be"):
        Transfer(tiny_agent, tiny_agent.make_env(partner="new"), remember_rows="yes")


def test_the_anchor_holds_the_latent_model_near_the_trained_weights_while_exploration_lasts(tiny_agent):
    """After each Equation 1 step the encoder and decoder move ``anchor`` of the way back to their trained weights,
    the fraction falling to 0 over ``explore_interactions``; at 0 they fine-tune freely, as in the paper."""
    def drift(anchor, interactions=8):
        transfer = Transfer(copy.deepcopy(tiny_agent), tiny_agent.make_env(partner="new"), bank_size=5, seed=1,
                            explore_interactions=100, anchor=anchor)
        trained = transfer.latent_parameters()[0].detach().clone()  # the encoder's first layer, as trained
        assert transfer.anchor_at(0) == anchor and transfer.anchor_at(50) == anchor / 2
        assert transfer.anchor_at(100) == 0
        for _ in range(interactions):
            transfer.interact()
        return float((transfer.latent_parameters()[0].detach() - trained).abs().max())

    free, held = drift(0.0), drift(0.5)
    assert free > 0 and held < free / 4
    with pytest.raises(ValueError, match=r"anchor must lie in \[0, 1\]"):
        Transfer(tiny_agent, tiny_agent.make_env(partner="new"), anchor=1.5)


def test_exploration_draws_among_the_decoders_best_rows(tiny_agent):
    """An exploring interaction executes one of the ``explore_top`` best-scored rows (the scores it was chosen with);
    ``explore_top=None`` draws from the whole bank, as the paper does."""
    def explored_ranks(explore_top):
        transfer = Transfer(copy.deepcopy(tiny_agent), tiny_agent.make_env(partner="new"), bank_size=12, epsilon=1.0,
                            explore_interactions=1000, latent_updates=1, explore_top=explore_top, seed=2)
        ranks = []
        for _ in range(30):
            record = transfer.interact()
            assert record["explored"]
            ranks.append(int((record["scores"] > record["scores"][record["choice"]]).sum()))
        return ranks

    assert max(explored_ranks(3)) <= 2 and len(set(explored_ranks(3))) > 1
    assert max(explored_ranks(None)) > 2
    with pytest.raises(ValueError, match="explore_top must be at least 1"):
        Transfer(tiny_agent, tiny_agent.make_env(partner="new"), explore_top=0)


def test_transfer_state_round_trips_everything(tiny_agent):
    """Saved mid-run and restored into a fresh Transfer (another seed, another bank size), it goes
    on exactly as the one never saved: choices, explorations, rewards, and the adapted networks."""
    import io

    original = Transfer(copy.deepcopy(tiny_agent), tiny_agent.make_env(partner="new"), seed=5, bank_size=6,
                        epsilon=0.5, explore_interactions=8, remember_rows=True)
    for _ in range(3):
        original.interact()
    blob = io.BytesIO()
    torch.save(original.state_dict(), blob)
    restored = Transfer(copy.deepcopy(tiny_agent), tiny_agent.make_env(partner="new"), seed=0, bank_size=4)
    restored.load_state_dict(torch.load(io.BytesIO(blob.getvalue()), weights_only=False))
    assert restored.config == original.config and restored.interactions_done == 3
    assert torch.equal(restored.row_plays, original.row_plays) and torch.equal(restored.row_rewards,
                                                                                original.row_rewards)
    for _ in range(4):
        a, b = original.interact(), restored.interact()
        assert (a["choice"], a["explored"], a["reward"]) == (b["choice"], b["explored"], b["reward"])
    for name in ("encoder", "decoder"):
        assert same(weights(getattr(original.agent, name)), weights(getattr(restored.agent, name)))
    assert original.rng.random() == restored.rng.random()
    with pytest.raises(ValueError, match="RILI-Transfer state"):
        restored.load_state_dict({"format": "something else"})


# RILI-Transfer's options removed after commit 7c8dfa9 at their old defaults (off), as a state saved then holds them.
OLD_TRANSFER_OFF = {"replay": 0.0, "repertoire": 0, "lookahead": 0.0, "policy_arm": False, "arm_epsilon": 0.1,
                    "arm_rate": 0.1}


def test_a_transfer_state_saved_with_the_removed_options_off_goes_on_as_saved(tiny_agent):
    """A state of commit 7c8dfa9 (its config holds every option it had, and its policy arm's keys) continues exactly
    where the removed options were off; where one was in use, the error names it and the commit."""
    import io

    from rili.agents.transfer import REMOVED_TRANSFER_OPTIONS, TransferConfig

    assert set(OLD_TRANSFER_OFF) == set(REMOVED_TRANSFER_OPTIONS)
    assert not set(OLD_TRANSFER_OFF) & set(TransferConfig().to_dict())
    original = Transfer(copy.deepcopy(tiny_agent), tiny_agent.make_env(partner="new"), seed=5, bank_size=6,
                        explore_interactions=8)
    for _ in range(3):
        original.interact()
    blob = io.BytesIO()
    torch.save(original.state_dict(), blob)
    state = torch.load(io.BytesIO(blob.getvalue()), weights_only=False)
    state = {**state, "config": {**state["config"], **OLD_TRANSFER_OFF}, "resumed": None,
             "arm_values": [float("nan")] * 2}
    restored = Transfer(copy.deepcopy(tiny_agent), tiny_agent.make_env(partner="new"), seed=0, bank_size=4)
    for option, value in (("policy_arm", True), ("replay", 0.5), ("lookahead", 0.5), ("repertoire", 200)):
        with pytest.raises(ValueError, match=f"uses {option}={value!r}, an option removed after commit 7c8dfa9") as error:
            restored.load_state_dict({**state, "config": {**state["config"], option: value}})
        assert "\n" not in str(error.value)
    # arm_epsilon and arm_rate acted through policy_arm alone: at another value with it off they did nothing
    restored.load_state_dict({**state, "config": {**state["config"], "arm_epsilon": 0.5, "arm_rate": 1.0}})
    assert restored.config == original.config and restored.interactions_done == 3
    for _ in range(3):
        a, b = original.interact(), restored.interact()
        assert (a["choice"], a["explored"], a["reward"]) == (b["choice"], b["explored"], b["reward"])
    with pytest.raises(ValueError, match=r"unknown RILI-Transfer option\(s\) replay \(replay: removed after commit "
                                         r"7c8dfa9\)"):
        TransferConfig.make(replay=0.5)


def test_transfer_options_live_in_one_config(tiny_agent):
    from rili.agents.transfer import TransferConfig

    defaults = TransferConfig()
    assert (defaults.bank_size, defaults.epsilon, defaults.explore_interactions,
            defaults.explore_top, defaults.anchor) == (40, 0.3, 50, 5, 0.03)
    # A state saved before explore_top existed explored the whole bank, one before anchor fine-tuned freely, and
    # each goes on doing so.
    saved = {k: v for k, v in dataclasses.asdict(defaults).items() if k != "explore_top"}
    assert TransferConfig.saved(saved) == TransferConfig(explore_top=None)
    saved = {k: v for k, v in dataclasses.asdict(defaults).items() if k != "anchor"}
    assert TransferConfig.saved(saved) == TransferConfig(anchor=0.0)
    assert TransferConfig.saved(defaults.to_dict()) == defaults
    transfer = Transfer(tiny_agent, tiny_agent.make_env(partner="new"), TransferConfig(bank_size=5), epsilon=0.2)
    assert transfer.config == TransferConfig(bank_size=5, epsilon=0.2) and len(transfer.bank) == 5
    with pytest.raises(ValueError, match="unknown RILI-Transfer option.*bank_size"):
        Transfer(tiny_agent, tiny_agent.make_env(partner="new"), bank=transfer.bank, banksize=5)


@pytest.mark.parametrize("method", ["scratch", "resume"])
def test_scratch_and_resume_train_on_the_new_partner_alone(tiny_agent, method):
    optimiser = copy.deepcopy(tiny_agent.actor_opt.state_dict())
    result = adapt(tiny_agent, "new", method, interactions=5, seed=2, progress=False)
    adapted = result.agent
    assert result.rewards.shape == (5,)
    assert adapted.interactions_done == 5 and adapted.buffer.total == 5
    assert adapted.buffer.partner_names == ["new"]
    assert not same(weights(adapted.actor), weights(tiny_agent.actor))  # both keep training the policy
    # Resume acts with the trained policy from the start; Scratch begins with random warmup.
    assert adapted.config.warmup == (0 if method == "resume" else tiny_agent.config.warmup)
    # The caller's agent is untouched, its optimiser's moments included.
    after = tiny_agent.actor_opt.state_dict()["state"]
    assert all(torch.equal(after[i]["exp_avg"], optimiser["state"][i]["exp_avg"]) for i in after)


@pytest.mark.parametrize("method", ["scratch", "resume"])
def test_the_new_partner_is_one_stream_even_where_training_started_afresh(method):
    """Circle's default restarts the stream in training (fresh_history, fresh_partner); adapting to the new partner
    does not: its interactions are one stream with one partner, as RILI-Transfer's are."""
    trained = Agent("circle", "rili", seed=0, **{**TINY, "recipe": "default"}, fresh_history=0.5)
    assert trained.config.fresh_partner
    trained.learn(12, progress=False)
    adapted = adapt(trained, "new", method, interactions=30, seed=1, progress=False).agent
    assert adapted.config.fresh_history == 0 and not adapted.config.fresh_partner
    assert adapted.buffer.position[:30].tolist() == list(range(30))  # no restart of the history
    assert adapted.env.interaction_index == 29  # nor of the partner's stream
    assert trained.config.fresh_history == 0.5  # the caller's agent keeps its configuration


def test_resume_starts_from_the_trained_networks_and_scratch_does_not(tiny_agent):
    # One interaction, no update yet (a window needs two interactions).
    resume = adapt(tiny_agent, "new", "resume", interactions=1, seed=2, progress=False).agent
    for name in ("actor", "critic", "critic_target", "encoder", "decoder"):
        assert same(weights(getattr(resume, name)), weights(getattr(tiny_agent, name)))
    scratch = adapt(tiny_agent, "new", "scratch", interactions=1, seed=2, progress=False).agent
    assert not same(weights(scratch.actor), weights(tiny_agent.actor))


def test_unknown_method_and_partner(tiny_agent):
    with pytest.raises(ValueError, match="transfer, scratch, resume"):
        adapt(tiny_agent, "new", "finetune", interactions=3)
    with pytest.raises(ValueError, match="unknown partner"):
        adapt(tiny_agent, "nobody", "transfer", interactions=3)
    with pytest.raises(ValueError, match="transfer"):
        adapt(tiny_agent, "new", "scratch", interactions=3, bank_size=4)
    sac = Agent("circle", "sac", seed=0, **TINY)
    sac.learn(3, progress=False)
    with pytest.raises(ValueError, match="learned latent"):
        adapt(sac, "new", "transfer", interactions=3)
    assert METHODS == ("transfer", "scratch", "resume")


def test_a_partner_of_your_own(tiny_agent):
    calls = []

    def stubborn(angle, interaction, rng):
        calls.append(1)
        return angle  # never moves

    result = adapt(tiny_agent, "stubborn", "transfer", interactions=4, progress=False, bank_size=4,
                   env_kwargs={"partners": {"stubborn": stubborn}})
    assert len(calls) == 3  # the partner reacts between interactions
    assert {r["partner"] for r in result.records} == {"stubborn"}
    scratch = adapt(tiny_agent, "stubborn", "scratch", interactions=3, progress=False,
                    env_kwargs={"partners": {"stubborn": stubborn}})
    assert scratch.agent.env.partners == {"stubborn": stubborn}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "circle-rili"
    argv = ["train", "circle", "rili", "--interactions", "25", "--out", str(out), "--no-progress",
            "--set", *(f"{k}={v}" for k, v in TINY.items())]
    assert main(argv) == 0
    return out


@pytest.mark.parametrize("method", METHODS)
def test_cli_adapt(tiny_run, tmp_path, method, capsys):
    out = tmp_path / method
    argv = ["adapt", str(tiny_run), "--partner", "new", "--method", method, "--interactions", "6", "--seed", "1",
            "--out", str(out), "--no-progress"]
    if method == "transfer":
        argv += ["--bank-size", "5", "--epsilon", "0.5", "--latent-updates", "2"]
    assert main(argv) == 0
    assert "mean reward" in capsys.readouterr().out
    with open(out / "rewards.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["interaction"]) for r in rows] == list(range(1, 7))
    assert all(float(r["reward"]) < 0 for r in rows)
    assert (out / "rewards.png").read_bytes()[:4] == b"\x89PNG"
    agent = Agent.load(out)
    if method == "transfer":
        assert (out / "transfer.pt").exists()
        assert set(rows[0]) == {"interaction", "reward", "choice", "explored"}
        assert all(0 <= int(r["choice"]) < 5 for r in rows)
        state = torch.load(out / "transfer.pt", weights_only=False)
        assert (state["config"]["bank_size"], state["config"]["epsilon"], state["latent_updates"]) == (5, 0.5, 2)
        assert state["interactions"] == 6
    else:
        assert agent.interactions_done == 6


@pytest.mark.parametrize("given, saved", [("3", 3), ("all", None)])
def test_cli_adapt_explore_top(tiny_run, tmp_path, given, saved):
    """``--explore-top N`` or ``all`` (the whole bank, TransferConfig's None) reaches the saved RILI-Transfer state."""
    out = tmp_path / given
    assert main(["adapt", str(tiny_run), "--partner", "new", "--method", "transfer", "--interactions", "2",
                 "--bank-size", "5", "--explore-top", given, "--out", str(out), "--no-progress"]) == 0
    assert torch.load(out / "transfer.pt", weights_only=False)["config"]["explore_top"] == saved


def test_cli_adapt_anchor(tiny_run, tmp_path, capsys):
    """``--anchor A`` reaches the saved RILI-Transfer state; one out of [0, 1] is one line naming the range."""
    out = tmp_path / "free"
    assert main(["adapt", str(tiny_run), "--partner", "new", "--method", "transfer", "--interactions", "2",
                 "--bank-size", "5", "--anchor", "0", "--out", str(out), "--no-progress"]) == 0
    assert torch.load(out / "transfer.pt", weights_only=False)["config"]["anchor"] == 0.0
    capsys.readouterr()
    assert main(["adapt", str(tiny_run), "--partner", "new", "--method", "transfer", "--anchor", "2",
                 "--out", str(tmp_path / "bad"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "anchor must lie in [0, 1]" in err


def test_cli_adapt_errors(tiny_run, tmp_path, capsys):
    assert main(["adapt", str(tiny_run), "--partner", "new", "--method", "nope", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "transfer, scratch, resume" in err
    assert main(["adapt", str(tmp_path / "missing"), "--partner", "new", "--method", "transfer"]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert main(["adapt", str(tiny_run), "--partner", "nobody", "--method", "scratch", "--no-progress"]) == 2
    assert "unknown partner" in capsys.readouterr().err


@pytest.mark.slow
def test_transfer_adapts_to_the_new_partner_faster_than_scratch(circle_rili_dynamics123):
    """The paper's second experiment in miniature: from a RILI trained on Dynamics 1-3, Circle's
    `new` partner. Over the first 100 interactions RILI-Transfer (default settings, the paper's
    procedure) earns more than RILI-Scratch, in the mean over three paired seeds (a seed gives
    both the same initial partner). Measured: Transfer -947, Scratch -1082; over 15 paired runs of 3 such agents
    Transfer won 12 (with replay=0.5, an option until commit 7c8dfa9: -896, and 15)."""
    agent = circle_rili_dynamics123
    seeds = (200, 201, 202)
    means = {method: float(np.mean([adapt(agent, "new", method, interactions=100, seed=s, progress=False)
                                    .rewards.mean() for s in seeds]))
             for method in ("transfer", "scratch")}
    assert means["transfer"] > means["scratch"], means


BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def benchmark(script: str, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    """benchmarks/``script`` with ``args``, in a process of its own."""
    return subprocess.run([sys.executable, str(BENCHMARKS / script), *args], check=check, capture_output=True,
                          text=True, timeout=600)


def new_partner_runs(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return benchmark("new_partner_runs.py", *args, check=check)


def test_the_new_partner_benchmark_summarises_each_methods_runs(tiny_run, tmp_path):
    """benchmarks/new_partner_runs.py: one JSON line per method, its figures those of the rewards it saves."""
    done = new_partner_runs(str(tiny_run), "--runs", "2", "--interactions", "5", "--budget", "smoke", "--save",
                            str(tmp_path / "{method}.npy"))
    rows = [json.loads(line) for line in done.stdout.strip().splitlines()]
    assert [row["method"] for row in rows] == list(METHODS)
    for row in rows:
        rewards = np.load(tmp_path / f"{row['method']}.npy")
        low, high = circle_reward_range(Agent.load(tiny_run).env)
        assert rewards.shape == (2, 5) and ((low <= rewards) & (rewards <= high)).all(), (low, high, rewards)
        assert row["all"] == pytest.approx(rewards.mean(), abs=0.06)
        assert row["first_fifth"] == pytest.approx(rewards[:, 0].mean(), abs=0.06)
    # Run r is seeded with r, as the experiment's: the same as adapt() called directly.
    direct = adapt(Agent.load(tiny_run), "new", "scratch", interactions=5, seed=1, progress=False).rewards
    np.testing.assert_allclose(np.load(tmp_path / "scratch.npy")[1], direct)


def test_the_new_partner_benchmarks_frozen_reference_is_the_unadapted_agents_evaluation(tiny_run, tmp_path):
    """``--methods frozen``: the trained agent playing the new partner as it is, mean action, learning nothing; the
    same stream as adapt()'s run r, so its first interaction is RILI-Resume's start without the policy's noise."""
    done = new_partner_runs(str(tiny_run), "--methods", "frozen", "--runs", "2", "--interactions", "4", "--save",
                            str(tmp_path / "{method}.npy"))
    row = json.loads(done.stdout.strip())
    rewards = np.load(tmp_path / "frozen.npy")
    assert row["method"] == "frozen" and rewards.shape == (2, 4)
    agent = Agent.load(tiny_run)
    env = agent.make_env(partner="new", switch_prob=0.0)
    expected = -np.asarray(agent.rollout(env, 4, seed=1, policy="mean")["costs"])
    np.testing.assert_allclose(rewards[1], expected)
    assert not np.allclose(rewards[0], rewards[1])  # run r is seeded with r
    # More runs in pieces: --first-run 1 is run 1 again.
    new_partner_runs(str(tiny_run), "--methods", "frozen", "--runs", "1", "--first-run", "1", "--interactions", "4",
                     "--save", str(tmp_path / "{method}-from-1.npy"))
    np.testing.assert_allclose(np.load(tmp_path / "frozen-from-1.npy")[0], rewards[1])


def test_the_new_partner_benchmark_takes_transfer_options_and_names_a_wrong_one(tiny_run, tmp_path):
    """``--set`` puts RILI-Transfer options on top of the budget's; an unknown one fails before any run, naming the
    accepted options."""
    command = [str(tiny_run), "--methods", "transfer", "--runs", "1", "--interactions", "3", "--budget", "smoke"]
    done = new_partner_runs(*command, "--set", "explore_interactions=0", "bank_size=3")
    row = json.loads(done.stdout.strip())
    assert row["options"] == {"bank_size": 3, "explore_interactions": 0}
    expected = adapt(Agent.load(tiny_run), "new", "transfer", interactions=3, seed=0, progress=False, bank_size=3,
                     explore_interactions=0).rewards
    assert row["all"] == pytest.approx(expected.mean(), abs=0.06)
    wrong = new_partner_runs(*command, "--set", "explore=3", check=False)
    assert wrong.returncode != 0
    assert "unknown RILI-Transfer option(s) explore" in wrong.stderr and "explore_interactions" in wrong.stderr


def test_the_regret_benchmark_replays_every_bank_row_from_the_partners_state(tiny_run):
    """benchmarks/transfer_regret.py: each row replayed in a copy of the environment gives the run's reward for the
    row it executed (the script checks it, or fails), so no row beats the best and the rank of a best row is 0; the
    bank oracle picks the best row each time, so over its first interaction it is the best row's reward."""
    done = benchmark("transfer_regret.py", str(tiny_run), "--runs", "2", "--interactions", "4", "--block", "1",
                     "--budget", "smoke")
    lines = [json.loads(line) for line in done.stdout.strip().splitlines()]
    runs, summary = lines[:-1], lines[-1]
    assert [r["run"] for r in runs] == [0, 1] and summary["runs"] == 2
    for r in runs:
        assert len(r["executed"]) == 4 and all(e <= b + 1e-6 for e, b in zip(r["executed"], r["best"]))
        assert all(rank >= 0 for rank in r["rank"])
        assert all(rank == 0 for rank, e, b in zip(r["rank"], r["executed"], r["best"]) if e == b)
        assert r["oracle"][0] == pytest.approx(r["best"][0])  # the same start, the same bank
    direct = adapt(Agent.load(tiny_run), "new", "transfer", interactions=4, seed=1, progress=False,
                   **BUDGETS["smoke"].transfer).rewards
    assert runs[1]["executed"] == pytest.approx(direct, abs=1e-3)  # run r is adapt()'s run with seed r
    assert summary["mean"]["executed"] == pytest.approx(np.mean([r["executed"] for r in runs], axis=0), abs=1e-3)
    wrong = benchmark("transfer_regret.py", str(tiny_run), "--partner", "nobody", check=False)
    assert wrong.returncode != 0 and "Traceback" not in wrong.stderr
    assert "unknown partner 'nobody'; accepted:" in wrong.stderr
