"""rili — robots that learn to influence partners whose latent dynamics change.

``import rili`` registers the environments ``rili/Circle-v0``, ``rili/CircleN-v0``,
``rili/Driving-v0``, ``rili/Robot-v0`` and ``rili/Tower-v0`` with Gymnasium.
"""

from rili.envs import ENVIRONMENTS, Interaction, PartnerEnv, make

__version__ = "0.1.0"
__all__ = ["ENVIRONMENTS", "Interaction", "PartnerEnv", "make", "__version__"]
