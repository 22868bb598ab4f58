"""Agents: one SAC core with latent-strategy variants (SAC, Oracle, LILI, SILI, RILI), and
populations of them trained together."""

from rili.agents.agent import Agent, read_checkpoint
from rili.agents.config import ALGORITHMS, AgentConfig, make_config
from rili.agents.population import Population

__all__ = ["ALGORITHMS", "Agent", "AgentConfig", "Population", "make_config", "read_checkpoint"]
