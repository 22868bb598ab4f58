"""One agent, five algorithms: the baselines are configurations of the same SAC core.

=======  ===========================================================================
sac      no latent at all: pi(a | s)
oracle   the policy is given the partner's true strategy (``info["strategy"]``)
lili     a learned latent from the previous interaction only (k = 1)
sili     LILI plus a reward for a stable latent (penalises the change of z between interactions)
rili     a learned latent from a GRU over the last k = 4 interactions
=======  ===========================================================================

A new variant is one more entry in :data:`ALGORITHMS`. Every algorithm trains under one of the
:data:`RECIPES` — ``paper`` (the paper's setting exactly) or ``default`` (faster learning; what
each of its changes bought is in docs/recipes.md) — so the comparison between algorithms stays fair;
:data:`ENV_RECIPES` holds a recipe's values for one environment alone (``default`` on Tower, Driving and
Circle).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from typing import Any

LATENTS = ("none", "oracle", "learned")
ENTROPY_TARGETS = ("box", "normalized")
PRECISIONS = ("float32", "bfloat16", "auto")


@dataclass
class AgentConfig:
    """Every hyperparameter of the agent; the dataclass defaults are the paper's setting (the
    ``paper`` recipe); :func:`make_config` applies the ``default`` recipe on top unless told otherwise.

    Attributes:
        recipe: the name in :data:`RECIPES` this config was made from (recorded in run directories).
        latent: ``"none"`` (SAC), ``"oracle"`` (true strategy) or ``"learned"`` (encoder).
        history: k, the interactions the encoder reads.
        latent_dim: size of z (the paper: 10).
        stability_weight: SILI's weight on ``-|z^{i+1} - z^i|^2`` added to the last reward of an interaction.
        hidden: width of the actor's and critics' two hidden layers (256).
        encoder_hidden: width of the GRU.
        decoder_hidden: width of the decoder's two hidden layers (64).
        batch_size: windows of k + 1 interactions per update (50); each brings H transitions.
        gamma: discount per step; it runs across interactions, so influence on the next one is valued.
        interaction_discount: if set, the discount over a whole interaction (per step its H-th root; ``gamma`` unused),
            so the agent looks as far ahead whatever H; an explicit ``gamma`` override turns it off.
        tau: Polyak rate of the target critics.
        lr, latent_lr: Adam learning rates of SAC and of the encoder/decoder.
        alpha: initial entropy temperature; ``autotune_alpha`` tunes it towards ``-act_dim``.
        entropy_target: where that target is measured: ``"box"`` (the paper's: in the action box, so a narrow box
            drives the policy towards uniform) or ``"normalized"`` (in [-1, 1]^d).
        reward_feedback: the policy and critics also see the previous step's (scaled) reward, which tells how far
            the partner is, so an imprecise latent can be corrected within the interaction.
        critic_layer_norm: LayerNorm (without affine weights) after each hidden layer of the critics, for targets
            that mix rare large penalties with small costs.
        per_step_decoder: the decoder predicts each step's reward from that step alone
            (:class:`~rili.agents.networks.Decoder`), not all H from the whole trajectory, which it can memorise.
        refine_latent: z is refined at every step from the interaction's steps so far (z_t = z + U(...), trained
            through the decoder: :meth:`~rili.agents.agent.Agent.latent_loss`), a belief that sharpens; where H > 1.
        encoder_per_step: each interaction enters the GRU as the mean of one small MLP of each step
            (:class:`~rili.agents.networks.StepEmbedding`), not one MLP of the whole interaction; where H > 1.
        decoder_sees_partner: the decoder reads the whole state (the paper). False: the partner's entries
            (``partner_obs``) are zeroed in its input and U's, so that what the partner does must come from z.
        partner_prediction_weight: the weight of the decoder's error on the partner's entries of each next state,
            added to Equation 1's, so z carries what the partner did; needs ``decoder_sees_partner=False``.
        latent_dynamics_weight: the weight of the decoder's error (one minus an R^2) predicting z^{n+1} from z^n and
            interaction n, added to Equation 1's, so z carries how the partner responds; not with ``latent_types``.
        latent_types: where positive and the partners keep their strategies (``fixed_strategies``), z is the
            posterior over this many partner types, one reward model each (:class:`~rili.agents.networks.TypeBelief`).
        latent_type_noise: the standard deviation (in scaled reward units) of each type's reward model: how sharply
            one interaction moves the belief.
        reward_scale: rewards are multiplied by this before entering the losses and the networks' inputs (the
            built-ins' are tens to hundreds per step). None: derived from the rewards of the warm-up (its first 20
            interactions at most), the power of 100 that brings their mean absolute value into [0.1, 10)
            (:func:`~rili.agents.agent.derived_reward_scale`), so that a task's reward unit does not matter.
        warmup: interactions of uniformly random actions before updates start.
        random_interactions: after warmup, the probability that a training interaction is played at random all the
            same, so that orders the policy's noise never reaches (Tower's pushes) are still tried.
        fresh_history: after warmup, the probability that a training interaction starts a new stream (the encoder's
            history from zeros), as every evaluation and new partner does.
        fresh_partner: where ``fresh_history`` starts a new stream, the partner is drawn afresh too (from the agent's
            stream), as in an evaluation. False: it carries on.
        updates_per_step: gradient updates per environment step (1, as in the paper).
        min_updates_per_interaction: a floor on the updates per interaction, for short interactions
            (Tower's H = 1 gets one update per interaction from ``updates_per_step`` alone).
        buffer_size: interactions kept in the replay buffer.
        device: ``"cpu"`` or ``"cuda"``.
        threads: torch intra-op threads (``None``: leave torch's default).
        precision: the update's arithmetic. ``"float32"`` (the paper's, and every recipe's); ``"bfloat16"``: the
            forward passes of the actor, critics, encoder and decoder in an update run under ``torch.autocast`` in
            bfloat16 (their matmuls, and so the matmuls of their gradients), while the weights, Adam's moments, the
            target critics' Polyak averages, the temperature log alpha, the policy's log-probability with its tanh
            correction, the GRU's state and every loss and its reduction stay float32: those are sums of many
            small terms or updates smaller than bfloat16's resolution (8 significant bits: a Polyak step of
            tau = 0.005 would round away), where only the matmuls' products are safe at 3 significant digits.
            Acting stays float32 (one row: casting the weights to bfloat16 costs more than the product).
            ``"auto"``: bfloat16 where the device multiplies it in hardware (a CUDA GPU of compute capability 8.0
            or more, a CPU with AVX512-BF16 or AMX), float32 elsewhere, resolved once per agent
            (:mod:`rili.agents.precision`, which lists what stays float32 and why; run.json and the checkpoint
            record the result). ``auto`` is opt-in: no recipe sets it.

    The options removed after commit 7c8dfa9 (which has them) are :data:`REMOVED_OPTIONS`.
    """

    recipe: str = "paper"
    latent: str = "learned"
    history: int = 4
    latent_dim: int = 10
    stability_weight: float = 0.0
    hidden: int = 256
    encoder_hidden: int = 128
    decoder_hidden: int = 64
    batch_size: int = 50
    gamma: float = 0.99
    interaction_discount: float | None = None
    tau: float = 0.005
    lr: float = 3e-4
    latent_lr: float = 1e-3
    alpha: float = 0.1
    autotune_alpha: bool = True
    entropy_target: str = "box"
    reward_feedback: bool = False
    critic_layer_norm: bool = False
    per_step_decoder: bool = False
    refine_latent: bool = False
    encoder_per_step: bool = False
    decoder_sees_partner: bool = True
    partner_prediction_weight: float = 0.0
    latent_dynamics_weight: float = 0.0
    latent_types: int = 0
    latent_type_noise: float = 1.0
    reward_scale: float | None = 0.01
    warmup: int = 20
    random_interactions: float = 0.0
    fresh_history: float = 0.0
    fresh_partner: bool = False
    updates_per_step: float = 1.0
    min_updates_per_interaction: float = 0.0
    buffer_size: int = 100_000
    device: str = "cpu"
    threads: int | None = None
    precision: str = "float32"

    def validate(self) -> "AgentConfig":
        """Raise ``ValueError`` naming any impossible value; return self."""
        for name, accepted in (("latent", LATENTS), ("entropy_target", ENTROPY_TARGETS), ("precision", PRECISIONS)):
            if getattr(self, name) not in accepted:  # before the type check, whose message would not list them
                raise ValueError(f"{name} must be one of {', '.join(accepted)}, got {getattr(self, name)!r}")
        enforce_field_types(self)
        checks = [
            (self.history >= 1, f"history (k) must be at least 1, got {self.history}"),
            (self.latent_dim >= 1, f"latent_dim must be at least 1, got {self.latent_dim}"),
            (self.stability_weight >= 0, f"stability_weight must be >= 0, got {self.stability_weight}"),
            (min(self.hidden, self.encoder_hidden, self.decoder_hidden) >= 1, "network widths must be >= 1"),
            (self.batch_size >= 1, f"batch_size must be at least 1, got {self.batch_size}"),
            (0.0 <= self.gamma < 1.0, f"gamma must lie in [0, 1), got {self.gamma}"),
            (self.interaction_discount is None or 0.0 <= self.interaction_discount < 1.0,
             f"interaction_discount must lie in [0, 1) or be None, got {self.interaction_discount}"),
            (0.0 < self.tau <= 1.0, f"tau must lie in (0, 1], got {self.tau}"),
            (self.lr > 0 and self.latent_lr > 0, "learning rates must be positive"),
            (self.alpha > 0, f"alpha must be positive, got {self.alpha}"),
            (self.partner_prediction_weight >= 0,
             f"partner_prediction_weight must be >= 0, got {self.partner_prediction_weight}"),
            (not (self.partner_prediction_weight > 0 and self.decoder_sees_partner),
             "partner_prediction_weight > 0 needs decoder_sees_partner=false (the decoder would predict its own "
             "input): set decoder_sees_partner=false or partner_prediction_weight=0"),
            (self.latent_dynamics_weight >= 0,
             f"latent_dynamics_weight must be >= 0, got {self.latent_dynamics_weight}"),
            (self.latent_types >= 0, f"latent_types must be >= 0, got {self.latent_types}"),
            (self.latent_type_noise > 0, f"latent_type_noise must be positive, got {self.latent_type_noise}"),
            (self.reward_scale is None or self.reward_scale > 0,
             f"reward_scale must be positive or None (derived from the warm-up), got {self.reward_scale}"),
            (self.warmup >= 0, f"warmup must be >= 0, got {self.warmup}"),
            (0.0 <= self.random_interactions <= 1.0,
             f"random_interactions must lie in [0, 1] (a probability), got {self.random_interactions}"),
            (0.0 <= self.fresh_history <= 1.0,
             f"fresh_history must lie in [0, 1] (a probability), got {self.fresh_history}"),
            (not (self.fresh_partner and self.fresh_history <= 0),
             "fresh_partner draws a new partner where fresh_history starts a new stream: set fresh_history > 0"),
            (self.min_updates_per_interaction >= 0,
             f"min_updates_per_interaction must be >= 0, got {self.min_updates_per_interaction}"),
            (self.updates_per_step >= 0, f"updates_per_step must be >= 0, got {self.updates_per_step}"),
            (self.buffer_size >= 2, f"buffer_size must be at least 2 interactions, got {self.buffer_size}"),
            (self.device == "cpu" or self.device.startswith("cuda"),
             f"device must be 'cpu' or 'cuda[:N]', got {self.device!r}"),
            (self.threads is None or self.threads >= 1, f"threads must be >= 1, got {self.threads}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def enforce_field_types(obj: Any, infinite_ok: frozenset[str] = frozenset()) -> None:
    """Make every field of the dataclass instance ``obj`` hold the type its annotation declares, in place
    (a frozen one too), or raise ``ValueError`` naming the field, the value and what it accepts.

    Values come from JSON (``--set``, ``run.json``), so a few conversions are made: an ``int`` field takes
    a float with no fraction (``2.0`` -> 2, not 2.5); a ``float`` field takes an int and must be finite
    (unless named in ``infinite_ok``); a ``tuple[X, ...]`` field takes a list (or one X: a tuple of one).
    ``bool`` is never an int here, nor an int a bool. ``X | None`` takes None; ``Any`` takes anything.
    """
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        converted = _as_type(value, hints[f.name], f.name, f.name in infinite_ok)
        if converted is not value:
            object.__setattr__(obj, f.name, converted)  # frozen dataclasses too: this is their construction


def _describe(annotation: Any) -> str:
    """What a value of ``annotation`` is, in words for an error message."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        return " or ".join("null" if a is type(None) else _describe(a) for a in args)
    if origin is tuple:
        plural = {bool: "true or false values", int: "integers", float: "finite numbers", str: "strings"}
        return f"a list of {plural.get(args[0], _describe(args[0]))}" if args else "a list"
    if origin is dict:
        return "a mapping"
    return {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}.get(
        annotation, getattr(annotation, "__name__", str(annotation)))


def _as_type(value: Any, annotation: Any, name: str, infinite_ok: bool = False) -> Any:
    """``value`` as ``annotation`` (see :func:`enforce_field_types`); ValueError naming ``name`` otherwise."""
    if annotation is Any:
        return value
    bad = ValueError(f"{name} must be {_describe(annotation)}, got {value!r}")
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is not type(None):
                try:
                    return _as_type(value, arg, name, infinite_ok)
                except ValueError:
                    pass
        raise bad
    if origin is tuple:
        items = value if isinstance(value, (list, tuple)) else [value]
        element = args[0] if args else Any
        try:
            converted = tuple(_as_type(v, element, name, infinite_ok) for v in items)
        except ValueError:
            raise bad from None
        return value if isinstance(value, tuple) and converted == value else converted
    if origin is dict:
        if not isinstance(value, dict):
            raise bad
        key_type, value_type = args if args else (Any, Any)
        converted = {_as_type(k, key_type, name): _as_type(v, value_type, f"{name}[{k!r}]", infinite_ok)
                     for k, v in value.items()}
        return value if all(converted[k] is value[k] for k in value) else converted
    if annotation is bool:
        if isinstance(value, bool):
            return value
        raise bad
    if annotation is int:
        if isinstance(value, bool):
            raise bad
        if isinstance(value, int):
            return value
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            return int(value)
        raise bad
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if not (infinite_ok or math.isfinite(value)):
            raise bad
        return float(value)
    if isinstance(annotation, type):
        if isinstance(value, annotation):
            return value
        raise bad
    return value  # an annotation this function does not know is left to the class's own checks


# The algorithms: overrides of AgentConfig's defaults.
ALGORITHMS: dict[str, dict[str, Any]] = {
    "sac": {"latent": "none"},
    "oracle": {"latent": "oracle"},
    "lili": {"latent": "learned", "history": 1},
    "sili": {"latent": "learned", "history": 1, "stability_weight": 1.0},
    "rili": {"latent": "learned", "history": 4},
}


# The training recipes: overrides of AgentConfig's defaults (the paper's), shared by every
# algorithm alike so that comparisons between algorithms stay fair. What each change bought is
# measured in docs/recipes.md.
RECIPES: dict[str, dict[str, Any]] = {
    "paper": {},
    "default": {
        "entropy_target": "normalized",  # the temperature no longer drives the policy towards uniform
        "reward_feedback": True,  # the policy corrects an imprecise latent within the interaction
        # 0.95 per step where H = 10: a horizon of about two interactions, in which influence on the next one
        # still pays; the same per interaction where interactions are shorter (Tower, H = 1), not 10x as far
        "interaction_discount": 0.95 ** 10,
        "min_updates_per_interaction": 10,  # Tower (H = 1) learns from 10 updates per interaction, not 1
        "encoder_hidden": 256,  # with decoder_hidden: a more precise latent (Circle, Driving: 128 does as well, faster)
        "decoder_hidden": 256,
        "decoder_sees_partner": False,  # Driving: z, not the partner car in the decoder's input, tells the merge lane
        # the latent learned step by step: each step's reward is a function of that step and the partner, so
        # one small network of a step, shared over the H steps, generalises where one of all H steps memorises
        # (both are the interaction as a whole where H = 1)
        "encoder_per_step": True,
        "per_step_decoder": True,
        # the policy and critics read z_t, refined from the interaction's steps so far: the rewards already seen
        # tell where the partner is (where H = 1 there is nothing to refine)
        "refine_latent": True,
        # the decoder also predicts the partner's part of each next state (Driving's partner car, whose x from step 6
        # on is the merge lane), so z must carry what the partner does, not only the reward it led to
        "partner_prediction_weight": 1.0,
        # where partners keep their strategy, a rule among a few (Tower's builders), z is a belief over 8 partner
        # types from the decoder's 8 reward models, which a window cannot key: the GRU's z lets its decoder memorise
        "latent_types": 8,
        # the rewards' scale from what the warm-up saw, so a task's reward unit does not matter (the built-ins keep 0.01)
        "reward_scale": None,
    },
}
DEFAULT_RECIPE = "default"

# Where one environment needs more than a recipe's shared values (as RL Zoo tunes each environment): the
# recipe's overrides for that environment alone, by short name, under any --set. Every algorithm gets them alike.
ENV_RECIPES: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {},
    "default": {
        # Tower's pushes matter only through their order (24 of them), and the policy's noise only tries orders near
        # its own: the order that builds one builder's tower may never be tried, and the critic cannot value an
        # order it never saw. One interaction in five played at random keeps trying them all.
        "tower": {"random_interactions": 0.2},
        # Driving: LayerNorm after each hidden layer of the critics, whose targets mix rare crashes (a penalty of 100
        # or more) with small steering costs. Measured, 3 seeds each at 3 000: the Oracle 15.8 (median) against
        # 17.5 without, RILI 16.6-17.3 against 16.8-18.2, at no extra time (docs/recipes.md, "LayerNorm critics").
        # Its encoder and decoder 128 wide, as Circle's: RILI 16.7 / 16.1 / 15.9 (median 16.1) against 17.3 / 16.6 /
        # 16.7 with 256, at 0.75x the time per update (docs/recipes.md, "A narrower latent on Circle", Driving's table).
        "driving": {"critic_layer_norm": True, "encoder_hidden": 128, "decoder_hidden": 128},
        # Circle: an evaluation (and a new person, experiment 2) starts from an empty history and a partner found
        # anywhere, and its first interactions decide where Dynamics 2 gets held for the rest of it; a training of one
        # long stream shows that start once. One interaction in 50 starts a fresh history with a freshly drawn partner,
        # and the decoder also predicts the next z, so z knows how the partner responds. 3 seeds at 3 000: RILI 193.4 /
        # 176.9 / 185.4 (median 185.4) against 197 / 217 / 230 without, the Oracle 130.4 (median) against 153.4
        # (docs/recipes.md, "The same at one restart in 50", "The Oracle under Circle's entry"). Its encoder and
        # decoder 128 wide, not 256: the same learning (RILI 153.2 / 186.3 / 253.8, median 186.3, against 185.4) at
        # 0.74x the time per update, so 3 000 interactions take 822 s on a 2-core AMD EPYC (docs/recipes.md, "A
        # narrower latent on Circle").
        "circle": {"fresh_history": 0.02, "fresh_partner": True, "latent_dynamics_weight": 0.02,
                   "encoder_hidden": 128, "decoder_hidden": 128},
    },
}


# The commit that still has the options removed since (REMOVED_OPTIONS, and RILI-Transfer's): their code, tests and
# measurements stay readable there.
REMOVED_AT = "7c8dfa9"

# AgentConfig's options removed after REMOVED_AT: none was in a recipe or an environment's entry, and none bought
# anything where measured (docs/recipes.md). Each one's old default (off), and the removed option it acted through
# alone (None: none), for the checkpoints and run.json files of then, which hold them all.
REMOVED_OPTIONS: dict[str, tuple[Any, str | None]] = {
    "critic_fourier_features": (0, None),
    "critic_fourier_scale": (3.0, "critic_fourier_features"),
    "n_step": (1, None),
    "policy_encoder_tau": (None, None),
    "latent_weight_decay": (0.0, None),
    "latent_type_spread": (False, None),
    "balanced_types": (False, None),
    "replay_priority": (0.0, None),
    "replay_priority_correction": (0.4, "replay_priority"),
    "random_when_failing": (False, None),
    "action_candidates": (0, None),
    "reset_at": ((), None),
}


def drop_removed_options(config: dict[str, Any], removed: dict[str, tuple[Any, str | None]],
                         what: str = "the saved configuration") -> dict[str, Any]:
    """``config`` without the keys of ``removed`` options where each holds its old default (or acted only through an
    option that does): what was saved then trains and acts as today's code does. An option that was in use is a
    one-line ValueError naming it and the commit that still has it (:data:`REMOVED_AT`)."""

    def off(name: str) -> bool:
        default = removed[name][0]
        value = config.get(name, default)
        return (tuple(value) if isinstance(value, list) else value) == default  # JSON keeps a tuple as a list

    used = [name for name, (_, through) in removed.items()
            if not off(name) and (through is None or not off(through))]
    if used:
        settings = ", ".join(f"{name}={config[name]!r}" for name in used)
        kind = "an option" if len(used) == 1 else "options"
        raise ValueError(f"{what} uses {settings}, {kind} removed after commit {REMOVED_AT}; "
                         f"load it with that commit's rili")
    return {key: value for key, value in config.items() if key not in removed}


def removed_note(names: list[str], removed_options: dict[str, Any]) -> str:
    """For an error on unknown options: which of ``names`` are among ``removed_options`` (empty: none)."""
    removed = [name for name in names if name in removed_options]
    return f" ({', '.join(removed)}: removed after commit {REMOVED_AT})" if removed else ""


def saved_config(config: dict[str, Any]) -> dict[str, Any]:
    """A whole configuration as an earlier version saved it (a checkpoint's, a run's ``run.json``),
    completed: the keys it lacks get :class:`AgentConfig`'s defaults, the paper's, because that is
    what the code did before each of them existed (every later mechanism is off there), not the
    value today's recipe would give them. Configurations from before recipes are ``paper``'s.
    Removed options are dropped where they were off, an error where not (:func:`drop_removed_options`)."""
    return {**AgentConfig().to_dict(), "recipe": "paper", **drop_removed_options(config, REMOVED_OPTIONS)}


def make_config(algorithm: str, recipe: str | None = None, env: str | None = None, **overrides: Any) -> AgentConfig:
    """The config of ``algorithm`` under ``recipe`` (:data:`DEFAULT_RECIPE` if None) for environment
    ``env`` (its :data:`ENV_RECIPES` entries; a short name or an id, None: none) with ``overrides`` applied
    on top (unknown keys are an error)."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r}; accepted: {', '.join(ALGORITHMS)}")
    recipe = overrides.pop("recipe", None) if recipe is None else recipe
    recipe = DEFAULT_RECIPE if recipe is None else recipe
    if recipe not in RECIPES:
        raise ValueError(f"unknown recipe {recipe!r}; accepted: {', '.join(RECIPES)}")
    overrides.pop("recipe", None)
    fields = {f.name for f in dataclasses.fields(AgentConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown agent parameter(s) {unknown}{removed_note(unknown, REMOVED_OPTIONS)}; "
                         f"accepted: {', '.join(sorted(fields))}")
    base = {**RECIPES[recipe], **env_recipe(recipe, env), **ALGORITHMS[algorithm]}
    if "gamma" in overrides and "interaction_discount" not in overrides:
        base.pop("interaction_discount", None)  # the gamma asked for is the one used
    return AgentConfig(**{**base, **overrides, "recipe": recipe}).validate()


def env_recipe(recipe: str, env: str | None) -> dict[str, Any]:
    """``recipe``'s overrides for environment ``env`` alone (:data:`ENV_RECIPES`; empty for None)."""
    if env is None:
        return {}
    from rili.envs import env_id

    wanted = env_id(env)
    return next((values for name, values in ENV_RECIPES.get(recipe, {}).items() if env_id(name) == wanted), {})
