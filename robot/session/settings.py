"""The model settings of a run or a session, range-checked before anything is created.

:class:`SessionSettings` is the one home of each setting's default (:mod:`planner.defaults`), range and
help text (its fields' metadata); :func:`add_settings_arguments` builds the command-line flags of both
command lines from it, and :func:`settings_from_args` reads them back. The module imports neither numpy
nor CasADi until a settings object is checked, so building a parser stays light.
"""

from __future__ import annotations

import argparse
import math
import numbers
from dataclasses import Field, asdict, dataclass, field, fields
from typing import Any, Iterable

from planner import defaults

__all__ = ["SessionSettings", "add_settings_arguments", "settings_from_args", "flag_name", "check_int", "check_float",
           "MAX_SEED"]

#: Largest seed (scikit-learn's ``random_state`` must fit in 32 bits).
MAX_SEED = 2**32 - 1
#: What ``--help`` says a ``None`` default means.
KIND_DEFAULT = "the task kind's"


def _invalid(message: str) -> Exception:
    from models.errors import InvalidInputError

    return InvalidInputError(message)


def check_int(name: str, value: Any, lo: int, hi: int) -> int:
    """``value`` as an ``int`` in ``[lo, hi]``; else :class:`~models.errors.InvalidInputError` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise _invalid(f"{name} must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise _invalid(f"{name} must be in [{lo}, {hi}], got {value}")
    return int(value)


def check_float(name: str, value: Any, lo: float, hi: float, *, open_lo: bool = False) -> float:
    """``value`` as a finite ``float`` in ``[lo, hi]`` (``(lo, hi]`` with ``open_lo``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _invalid(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise _invalid(f"{name} must be finite, got {value!r}")
    if (v <= lo if open_lo else v < lo) or v > hi:
        raise _invalid(f"{name} must be in {'(' if open_lo else '['}{lo:g}, {hi:g}], got {value!r}")
    return v


def _int(default: int | None, lo: int, hi: int, help: str) -> Any:
    """A field holding an integer in ``[lo, hi]`` (``None``, the task kind's value, allowed where it is the default)."""
    return field(default=default, metadata={"type": int, "range": (lo, hi), "open_lo": False, "help": help})


def _float(default: float, lo: float, hi: float, help: str, *, open_lo: bool = False) -> Any:
    """A field holding a finite float in ``[lo, hi]`` (``(lo, hi]`` with ``open_lo``)."""
    return field(default=default, metadata={"type": float, "range": (lo, hi), "open_lo": open_lo, "help": help})


def _flag(help: str) -> Any:
    """A field holding ``True``, ``False`` or ``None`` (the task kind's choice, the default): ``--NAME`` and
    ``--no-NAME`` on the command line."""
    return field(default=None, metadata={"type": bool, "range": None, "help": help})


def _name(help: str, metavar: str = "NAME", kind_default: str = KIND_DEFAULT) -> Any:
    """A field holding a name (checked by :meth:`SessionSettings.__post_init__`), ``None`` (the task kind's
    choice, ``kind_default`` says which) by default."""
    return field(default=None, metadata={"type": str, "range": None, "help": help, "metavar": metavar,
                                         "kind_default": kind_default})


@dataclass(frozen=True)
class SessionSettings:
    """What fixes the queries of a run besides the demonstrations (stored in a session's manifest).

    Each field's range and help text are its metadata (``metadata["range"]``, ``metadata["help"]``); its
    default is :mod:`planner.defaults`'s. ``None`` means the task kind's own value.

    Attributes:
        seed: seeds the BGMM, the planner and the strategy's draws, in ``[0, 2^32 - 1]``.
        strategy: a name of :data:`planner.strategies.STRATEGIES` or an alias of one (stored resolved).
        n_components: BGMM components, 1..200.
        q_components: components of ``q(x)``, 1..64.
        n_queries: queries of the multi-start per round, 1..100.
        batch: demonstrations per round of a simulated run, 1..100.
        stabilizer: a name of :data:`planner.kinds.STABILIZERS`.
        stop_at: the stopping rule's threshold on the monitor, in ``(0, 1]``.
        max_reproduction_error: the stopping rule's bound on the fidelity monitor (how far the executed
            policy's predicted paths from the demonstrations' starts lie from the demonstrations), in
            units of the task's length unit, ``(0, 1e3]``.
        beta: weight of the region prior, in ``(0, 1e6]``.
        prune_dof: the BGMM's pruning threshold, in ``[0, 1e6]``.
        tolerance: how far a recorded state may lie outside the region or inside an obstacle, in units of
            the task's length unit (a 2D task's: half the region's largest side), ``[0, 1e3]``.
        fit_seeds: BGMM initialisations per refit, the one the monitor predicts best kept, 1..20
            (``None``: the task kind's, :data:`planner.defaults.FIT_SEEDS` unless the kind sets one).
        fit_warm: whether each refit also tries a fit warm-started from the last kept one (``None``: the
            task kind's, :data:`planner.defaults.FIT_WARM` unless the kind sets one).
    """

    seed: int = _int(defaults.SEED, 0, MAX_SEED, "seeds the BGMM, the planner and the strategy's draws")
    strategy: str | None = _name("query strategy, a name of planner.strategies.STRATEGIES",
                                 metavar="STRATEGY")
    n_components: int | None = _int(None, 1, 200, "BGMM components")
    q_components: int | None = _int(None, 1, 64, "components of q(x)")
    n_queries: int = _int(defaults.N_QUERIES, 1, 100, "queries of the multi-start per round")
    batch: int = _int(defaults.BATCH, 1, 100, "demonstrations per round")
    stabilizer: str | None = _name(
        "the tracker's covariance (planner.kinds.STABILIZERS): fitted to the demonstrations, that fit held at "
        "the goal (also loosened away from it, or near the BGMM's data), the LQR's own, or (auto) the one that "
        "reproduces the demonstrations best of those the planning model does not predict to succeed less often",
        kind_default="the task kind's: the Panda's task space calibrated, else auto")
    stop_at: float = _float(defaults.STOP_AT, 0.0, 1.0, "threshold of the stopping rule on the predicted success",
                            open_lo=True)
    max_reproduction_error: float = _float(
        defaults.MAX_REPRODUCTION_ERROR, 0.0, 1e3,
        "the stopping rule's bound on how far the policy's predicted paths from the demonstrations' starts lie "
        "from them, in units of the task's length unit", open_lo=True)
    beta: float = _float(defaults.BETA, 0.0, 1e6, "weight of the region prior β", open_lo=True)
    prune_dof: float = _float(defaults.PRUNE_DOF, 0.0, 1e6,
                              "drop BGMM components whose Wishart dof grew by less than this over the prior "
                              "(0 keeps every component: the paper's all-components predictive, math.md §1)")
    tolerance: float = _float(defaults.TOLERANCE, 0.0, 1e3,
                              "how far a recorded state may lie outside the region or inside an obstacle, in "
                              "units of the task's length unit (a 2D task's: half the region's largest side)")
    fit_seeds: int | None = _int(None, 1, 20, "BGMM initialisations per refit; the fit whose executed policy the "
                                 "planning model predicts to succeed most often is kept")
    fit_warm: bool | None = _flag("each refit also tries a fit warm-started from the last kept one, kept when the "
                                  "planning model predicts it to succeed more often")

    def __post_init__(self) -> None:
        from planner.kinds import STABILIZERS
        from planner.strategies import resolve_strategy

        set_ = object.__setattr__
        for f in fields(self):
            value, bounds = getattr(self, f.name), f.metadata["range"]
            if f.metadata["type"] is bool and not (value is None or isinstance(value, bool)):
                raise _invalid(f"{f.name} must be true or false, got {value!r}")
            if bounds is None or (value is None and f.default is None):
                continue
            if f.metadata["type"] is int:
                set_(self, f.name, check_int(f.name, value, *bounds))
            else:
                set_(self, f.name, check_float(f.name, value, *bounds, open_lo=f.metadata["open_lo"]))
        if self.strategy is not None:
            set_(self, "strategy", resolve_strategy(self.strategy))
        if self.stabilizer is not None and self.stabilizer not in STABILIZERS:
            raise _invalid(f"stabilizer must be one of {', '.join(STABILIZERS)}, got {self.stabilizer!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> SessionSettings:
        """The settings of :meth:`to_dict` (unknown keys are refused)."""
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise _invalid(f"unknown settings {sorted(unknown)} (known: {', '.join(sorted(known))})")
        return cls(**data)

    def learner(self, task: Any, *, demonstrations: list | None = None, jobs: int | None = None,
                state: dict | None = None):
        """The :class:`~planner.loop.ActiveLearner` of these settings on ``task``'s simulated world.

        Args:
            demonstrations: the initial demonstrations, in the task file's units (converted to the
                world's, :attr:`robot.units.LengthUnit.demonstration_to_model`; default: the world's
                teacher demonstrates from the task's starts).
            jobs: cores of the planner (results do not depend on it).
            state: the :meth:`~planner.loop.ActiveLearner.state` of the learner this one continues: with
                ``fit_warm``, its fit is warm-started as that learner's chain of fits would be (the state's
                rounds are restored by the caller).
        """
        from planner.loop import ActiveLearner
        from robot.registry import make_world

        world = make_world(task, seed=self.seed)
        if demonstrations is not None:
            demonstrations = [world.units.demonstration_to_model(d) for d in demonstrations]
        return ActiveLearner(
            world,
            strategy=self.strategy,
            seed=self.seed,
            n_components=self.n_components,
            q_components=self.q_components,
            n_queries=self.n_queries,
            batch=self.batch,
            stabilizer=self.stabilizer,
            stop_at=self.stop_at,
            max_reproduction_error=self.max_reproduction_error,
            problem_options={"beta": self.beta},
            planner_options={"n_jobs": jobs},
            policy_options={"prune_dof": self.prune_dof},
            demonstrations=demonstrations,
            fit_seeds=self.fit_seeds,
            fit_warm=self.fit_warm,
            warm_fit=_warm_fit(world, self.fit_warm, state),
        )


def _warm_fit(world: Any, fit_warm: bool | None, state: dict | None) -> dict | None:
    """The chain of warm-started fits a learner of ``fit_warm`` continues from ``state`` (``None``: none)."""
    if state is None or "fit_warm" not in state:
        return None
    on = world.defaults.get("fit_warm", defaults.FIT_WARM) if fit_warm is None else fit_warm
    return state["fit_warm"] if on and world.planning_model is not None else None


def flag_name(field_name: str) -> str:
    """The command-line flag of a settings field: ``stop_at`` -> ``--stop-at``."""
    return "--" + field_name.replace("_", "-")


def _fields(names: Iterable[str] | None) -> list[Field]:
    by_name = {f.name: f for f in fields(SessionSettings)}
    if names is None:
        return list(by_name.values())
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise KeyError(f"no setting {unknown[0]!r}; settings: {', '.join(by_name)}")
    return [by_name[n] for n in names]


def _help(f: Field, text: str | None = None) -> str:
    """A field's help text (or ``text``) with its range and default, as ``--help`` prints it."""
    text = f.metadata["help"] if text is None else text
    bounds = f.metadata["range"]
    if bounds is not None:
        lo, hi = (f"{v:g}" if f.metadata["type"] is float else str(v) for v in bounds)
        text += f", in {'(' if f.metadata['open_lo'] else '['}{lo}, {hi}]"
    if f.default is None:
        text += f" (default: {f.metadata.get('kind_default', KIND_DEFAULT)})"
    else:
        text += f" (default {f.default:g})"
    return text.replace("%", "%%")


def add_settings_arguments(parser: argparse.ArgumentParser | Any, fields: Iterable[str] | None = None,
                           help: dict[str, str] | None = None) -> None:
    """Add a flag for each named :class:`SessionSettings` field (default: every field) to ``parser``
    (a parser or an argument group): ``--stop-at`` for ``stop_at``, typed, defaulting to the field's
    default, its help the field's (or ``help[name]``) followed by its range and default. The values are
    not range-checked here: :func:`settings_from_args` does, naming the flag."""
    for f in _fields(fields):
        kwargs: dict[str, Any] = {"type": f.metadata["type"], "default": f.default,
                                  "help": _help(f, (help or {}).get(f.name))}
        if f.metadata["type"] is bool:
            del kwargs["type"]
            kwargs["action"] = argparse.BooleanOptionalAction
        if "metavar" in f.metadata:
            kwargs["metavar"] = f.metadata["metavar"]
        parser.add_argument(flag_name(f.name), **kwargs)


def settings_from_args(args: argparse.Namespace, fields: Iterable[str], **overrides: Any) -> SessionSettings:
    """The :class:`SessionSettings` of the flags of ``fields`` that :func:`add_settings_arguments` added
    (the other fields at their defaults, ``overrides`` over both), range-checked.

    Raises:
        InvalidInputError: a value out of range, its message naming the flag (``--stop-at must be ...``).
    """
    from models.errors import InvalidInputError

    names = [f.name for f in _fields(fields)]
    try:
        return SessionSettings(**({name: getattr(args, name) for name in names} | overrides))
    except InvalidInputError as exc:
        message = str(exc)
        for name in sorted(names + list(overrides), key=len, reverse=True):
            if message.startswith(name + " "):
                raise InvalidInputError(flag_name(name) + message[len(name):]) from None
        raise
