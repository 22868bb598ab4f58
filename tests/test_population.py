"""Populations: member k trains as the agent alone with seed k, saves as an ordinary run, resumes exactly."""

import json
import os

import numpy as np
import pytest
import torch

from rili.agents import Agent, Population
from rili.agents.config import ALGORITHMS
from rili.agents.population import CHECKPOINT, PREVIOUS, member_dir, read_population

TINY = dict(hidden=32, encoder_hidden=16, decoder_hidden=8, batch_size=8, warmup=4, buffer_size=100)


def weights(agent: Agent) -> dict[str, torch.Tensor]:
    return {f"{name}.{key}": value.detach().clone() for name, module in agent.modules().items()
            if isinstance(module, torch.nn.Module) for key, value in module.state_dict().items()}


def max_difference(a: Agent, b: Agent) -> float:
    wa, wb = weights(a), weights(b)
    assert wa.keys() == wb.keys()
    return max(float((wa[k] - wb[k]).abs().max()) for k in wa)


@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_each_member_trains_as_the_agent_alone_with_its_seed(algorithm):
    costs: dict[int, list[float]] = {0: [], 3: []}
    population = Population("circle", algorithm, seeds=[0, 3], **TINY)
    population.learn(14, progress=False, callback=lambda m, row: costs[m.seed].append(row["cost"]))
    for member in population.members:
        alone = Agent("circle", algorithm, seed=member.seed, **TINY)
        alone_costs = []
        alone.learn(14, progress=False, callback=lambda a, row: alone_costs.append(row["cost"]))
        assert member.updates_done == alone.updates_done > 0
        # The same interactions (the same actions, so the same costs) and the same weights, to float tolerance.
        np.testing.assert_allclose(costs[member.seed], alone_costs, rtol=1e-4)
        assert max_difference(member, alone) < 1e-4
        assert abs(member.log_alpha.item() - alone.log_alpha.item()) < 1e-5
    # The members really are different agents.
    assert max_difference(*population.members) > 1e-3


def test_a_population_of_one_is_the_ordinary_agent_and_options_carry_through():
    options = dict(TINY, refine_latent=False, critic_layer_norm=True, encoder_per_step=True,
                   latent_dynamics_weight=0.3, fresh_history=0.3, fresh_partner=True)
    refined = dict(TINY, stability_weight=0.5, latent_dynamics_weight=0.3)  # default's refined latent, SILI's reward
    population = Population("circle", "rili", seeds=[5], **refined).learn(10, progress=False)
    alone = Agent("circle", "rili", seed=5, **refined).learn(10, progress=False)
    assert max_difference(population.members[0], alone) < 1e-4  # refine_latent, SILI's reward, latent dynamics too
    population = Population("circle", "rili", seeds=[5], **options).learn(10, progress=False)
    alone = Agent("circle", "rili", seed=5, **options).learn(10, progress=False)
    assert max_difference(population.members[0], alone) < 1e-4


def test_a_population_predicts_the_partner_as_its_members_alone_would():
    """partner_prediction_weight on Driving (the decoder's second output: the partner car), batched."""
    options = dict(TINY, partner_prediction_weight=0.5)
    population = Population("driving", "rili", seeds=[1, 2], **options).learn(8, progress=False)
    for member in population.members:
        alone = Agent("driving", "rili", seed=member.seed, **options).learn(8, progress=False)
        assert member.decoder.predicted == 2 and member.updates_done == alone.updates_done > 0
        assert max_difference(member, alone) < 1e-4


def test_a_population_of_type_beliefs_trains_as_its_members_alone_would():
    """latent_types on Tower: the belief, computed from the decoder of types, under each member's weights."""
    options = dict(TINY, latent_types=4)
    population = Population("tower", "rili", seeds=[1, 2], **options).learn(12, progress=False)
    for member in population.members:
        alone = Agent("tower", "rili", seed=member.seed, **options).learn(12, progress=False)
        assert member.types == 4 and member.updates_done == alone.updates_done > 0
        assert max_difference(member, alone) < 1e-4


def test_the_weights_members_act_with_are_the_ones_the_update_steps():
    population = Population("circle", "sac", seeds=[0, 1], **TINY)
    member = population.members[1]
    before = member.actor.trunk[0].weight.detach().clone()
    population.learn(8, progress=False)
    assert not torch.equal(before, member.actor.trunk[0].weight)
    stacked = population.params["nets.actor.trunk.0.weight"]
    assert torch.equal(stacked[1], member.actor.trunk[0].weight)


def test_a_killed_population_resumes_exactly(tmp_path):
    uninterrupted = Population("circle", "rili", seeds=[0, 1], **TINY).learn(16, progress=False)
    first = Population("circle", "rili", seeds=[0, 1], **TINY)
    first.learn(10, progress=False, log_dir=tmp_path, checkpoint_every=5)
    resumed = Population.load(tmp_path)
    assert resumed.interactions_done == 10 and resumed.seeds == [0, 1]
    resumed.learn(6, progress=False, log_dir=tmp_path)
    for a, b in zip(uninterrupted.members, resumed.members):
        assert max_difference(a, b) == 0.0  # bit-identical
    # Each member's log has one row per interaction, none repeated.
    rows = (member_dir(tmp_path, 1) / "progress.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 16


def test_a_kill_in_the_middle_of_a_save_resumes_from_the_last_common_point(tmp_path):
    population = Population("circle", "sac", seeds=[0, 1], **TINY)
    population.learn(6, progress=False, log_dir=tmp_path, checkpoint_every=3)  # saved at 3 and 6
    # As if killed after member 0 wrote its checkpoint at 6 and before member 1 did:
    seed1 = member_dir(tmp_path, 1)
    os.replace(seed1 / PREVIOUS, seed1 / CHECKPOINT)
    resumed = Population.load(tmp_path)
    assert resumed.interactions_done == 3
    assert all(m.interactions_done == 3 for m in resumed.members)


def test_a_members_checkpoint_is_an_ordinary_one_of_its_own_size(tmp_path):
    population = Population("circle", "rili", seeds=[0, 1, 2], **TINY).learn(8, progress=False)
    population.save(tmp_path)
    assert read_population(tmp_path)["seeds"] == [0, 1, 2]
    member = Agent.load(member_dir(tmp_path, 2) / CHECKPOINT)
    assert member.seed == 2 and member.interactions_done == 8
    assert max_difference(member, population.members[2]) == 0.0
    sizes = [os.path.getsize(member_dir(tmp_path, s) / CHECKPOINT) for s in (0, 1, 2)]
    alone = Agent("circle", "rili", seed=0, **TINY).learn(8, progress=False)
    alone.save(tmp_path / "alone.pt")
    assert max(sizes) < 1.1 * os.path.getsize(tmp_path / "alone.pt")  # not all members' weights
    # Continued alone, a member goes on as that agent would (its Adam state came with it).
    obs, info = member.reset()
    assert member.act(obs, 0, member.next_latent(info), "mean").shape == (2,)
    member.learn(2, progress=False)


@pytest.mark.parametrize("seeds, match", [([], "at least one seed"), ([1, 1], "more than once"),
                                          ([0, -2], "must be >= 0")])
def test_bad_seeds_are_clear_errors(seeds, match):
    with pytest.raises(ValueError, match=match):
        Population("circle", "sac", seeds=seeds, **TINY)


def test_members_must_match(tmp_path):
    with pytest.raises(ValueError, match="share environment, its arguments, algorithm and configuration"):
        Population.from_members([Agent("circle", "sac", seed=0, **TINY), Agent("circle", "oracle", seed=1, **TINY)])
    ahead = Agent("circle", "sac", seed=1, **TINY).learn(2, progress=False)
    with pytest.raises(ValueError, match="same point of training"):
        Population.from_members([Agent("circle", "sac", seed=0, **TINY), ahead])
    with pytest.raises(ValueError, match="not a population directory"):
        Population.load(tmp_path)
    (tmp_path / "population.json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="not a rili population"):
        Population.load(tmp_path)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_the_population_update_on_cuda_matches_the_cpu():
    cpu = Population("circle", "rili", seeds=[0, 1], **TINY).learn(8, progress=False)
    gpu = Population("circle", "rili", seeds=[0, 1], device="cuda", **TINY).learn(8, progress=False)
    for a, b in zip(cpu.members, gpu.members):
        wa, wb = weights(a), weights(b)
        assert max(float((wa[k] - wb[k].cpu()).abs().max()) for k in wa) < 1e-3


def test_members_trained_alone_continue_as_a_population_at_a_common_point(tmp_path):
    from rili.runs import RunSpec, train, train_population

    specs = [RunSpec("circle", "sac", seed, 6, {}, dict(TINY), 3) for seed in (0, 1)]
    dirs = [tmp_path / f"alone-{s.seed}" for s in specs]
    for spec, folder in zip(specs, dirs):
        train(spec, folder)
    longer = [RunSpec("circle", "sac", s.seed, 9, {}, dict(TINY), 3) for s in specs]
    population = train_population(longer, tmp_path / "population", run_dirs=dirs)
    assert population.interactions_done == 9
    # One member with a checkpoint and one without cannot be one population.
    fresh = [RunSpec("circle", "sac", seed, 6, {}, dict(TINY), 3) for seed in (2, 3)]
    train(fresh[0], tmp_path / "alone-2")
    with pytest.raises(ValueError, match="cannot train them as one population"):
        train_population(fresh, tmp_path / "mixed", run_dirs=[tmp_path / "alone-2", tmp_path / "alone-3"])
