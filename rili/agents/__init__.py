"""Agents: one SAC core with latent-strategy variants (SAC, Oracle, LILI, SILI, RILI)."""

from rili.agents.agent import Agent, read_checkpoint
from rili.agents.config import ALGORITHMS, AgentConfig, make_config

__all__ = ["ALGORITHMS", "Agent", "AgentConfig", "make_config", "read_checkpoint"]
