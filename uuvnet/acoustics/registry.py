"""Channel models by name: the built-ins, installed plug-ins and (when allowed) import paths.

Each slot (``channel.propagation``, ``channel.reception``, ``channel.noise``,
``channel.mac``, ``channel.duplex``) takes a built-in name, the name of a plug-in an
installed package registers in the entry-point group ``uuvnet.channel`` (the way pytest
and Jupyter find theirs), or an import path ``"package.module:Name"``. A scenario file is
data: an import path runs code, so it is honoured only with the user's permission
(``allow_import=True``, the CLI's ``--allow-import``), and nothing is imported without it.
A model's factory must be a class or a Python function; it is called with the resolved
:class:`~uuvnet.core.config.ChannelConfig` (its own parameters are in
``cfg.model_options``) and must return an object of the slot's protocol. Every problem
is a :class:`ModelError` naming the key (docs/channel.md, "Trust").

:class:`ChannelModels` also puts the models to work for a channel (``Delays``, ``Phy``,
``Mac``): there a plug-in's outputs are checked where they enter (:func:`checked_batch`,
:func:`checked_scalar_delay`, :func:`checked_time`, raising :class:`ModelOutputError`);
uuvnet's own models (:func:`is_builtin`) skip the checks.
"""

from __future__ import annotations

import importlib
import inspect
import math
import numbers
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from contextvars import ContextVar
from functools import partial
from importlib.metadata import entry_points
from typing import Any

import numpy as np

from uuvnet.acoustics.duplex import DuplexRule, FullDuplex, HalfDuplex
from uuvnet.acoustics.mac import (
    AlohaBackoff,
    CarrierSense,
    Immediate,
    Mac,
    MediumAccess,
)
from uuvnet.acoustics.noise import NoiseModel, WenzNoise
from uuvnet.acoustics.profiles import resolve
from uuvnet.acoustics.propagation import (
    Delays,
    NoDelay,
    PropagationDelay,
    PropagationModel,
    SoundSpeedProfile,
    mackenzie_sound_speed,
)
from uuvnet.acoustics.reception import BernoulliLoss, LinkBudget, NoLoss, Phy, ReceptionModel
from uuvnet.acoustics.transducer import Transducer
from uuvnet.core.config import ChannelConfig

__all__ = [
    "BUILTINS",
    "ENTRY_POINT_GROUP",
    "PROTOCOLS",
    "ChannelModels",
    "ModelError",
    "ModelOutputError",
    "build",
    "build_all",
    "check_channel",
    "checked_batch",
    "checked_scalar_delay",
    "checked_time",
    "import_permission",
    "is_builtin",
    "plugin_names",
]

#: The entry-point group in which installed packages register channel models.
ENTRY_POINT_GROUP = "uuvnet.channel"
#: Whether import paths are allowed now (set by :func:`import_permission`).
_ALLOW_IMPORT: ContextVar[bool] = ContextVar("uuvnet_allow_import", default=False)

Factory = Callable[[ChannelConfig], Any]


class ModelError(ValueError):
    """A channel model that cannot be built: ``key`` is the dotted scenario key."""

    def __init__(self, key: str, value: object, why: str) -> None:
        super().__init__(key, value, why)  # rebuilt from its args (SimPy, pickling)
        self.key = key
        self.value = value
        self.why = why

    def __str__(self) -> str:
        return f"{self.key} = {self.value!r}: {self.why}"


class ModelOutputError(ModelError):
    """A plug-in model returned a value outside its contract while a run was going on
    (a NaN delay, a probability of 1.7, an array of the wrong length)."""


def checked_time(cfg: ChannelConfig, method: str, value: Any, now: float, now_ok: bool) -> float:
    """A MAC's time as a float: finite and >= now (``first_attempt``, ``now_ok``) or > now
    (``retry``), or :class:`ModelOutputError` naming the key and the value."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    t = float(value) if ok else math.nan
    if not (math.isfinite(t) and (t >= now if now_ok else t > now)):
        rule = ">= now" if now_ok else "> now, or None"
        raise ModelOutputError(
            "channel.mac",
            cfg.mac,
            f"{method} returned {value!r} at t = {now:g} s: expected a finite time {rule}",
        )
    return t


def checked_batch(
    cfg: ChannelConfig,
    slot: str,
    method: str,
    value: Any,
    n: int,
    lo: float,
    hi: float,
    rule: str,
) -> np.ndarray:
    """A plug-in's batch of ``n`` values in [lo, hi] (one value for all is allowed only
    for the PER) as a float array, or :class:`ModelOutputError` naming the key and the
    value."""
    name = getattr(cfg, slot)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelOutputError(
            f"channel.{slot}", name, f"{method} returned {value!r}: expected {rule}"
        ) from None
    if arr.shape != (n,) and not (arr.shape == () and slot == "reception"):
        raise ModelOutputError(
            f"channel.{slot}",
            name,
            f"{method} returned shape {arr.shape} for {n} receivers: expected {n} values",
        )
    bad = ~(np.isfinite(arr) & (arr >= lo) & (arr <= hi))
    if bad.any():
        v = float(arr.flat[int(np.flatnonzero(bad)[0])])
        raise ModelOutputError(f"channel.{slot}", name, f"{method} returned {v!r}: expected {rule}")
    return arr


def checked_scalar_delay(
    cfg: ChannelConfig, scalar_delay: Callable[[float], float]
) -> Callable[[float], float]:
    """A plug-in's one-link ``scalar_delay`` whose every value is checked: a finite delay
    >= 0 s, or :class:`ModelOutputError` naming the key and the value."""

    def checked(distance_m: float) -> float:
        value = scalar_delay(distance_m)
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if not (ok and math.isfinite(value) and value >= 0.0):
            why = f"scalar_delay returned {value!r}: expected a finite delay >= 0 s"
            raise ModelOutputError("channel.propagation", cfg.propagation, why)
        return float(value)

    return checked


def _mackenzie(cfg: ChannelConfig) -> PropagationDelay:
    if cfg.temperature_c is None:
        raise ValueError("needs channel.temperature_c (with salinity_ppt and depth_m)")
    return PropagationDelay(mackenzie_sound_speed(cfg.temperature_c, cfg.salinity_ppt, cfg.depth_m))


def _constant(cfg: ChannelConfig) -> PropagationDelay:
    if cfg.sound_speed_m_s is None:
        raise ValueError("needs channel.sound_speed_m_s")
    return PropagationDelay(cfg.sound_speed_m_s)


def _profile(cfg: ChannelConfig) -> SoundSpeedProfile:
    if not cfg.sound_speed_profile:
        raise ValueError("needs channel.sound_speed_profile = [[depth_m, c_m_s], ...]")
    return SoundSpeedProfile(cfg.sound_speed_profile)


def _link_budget(cfg: ChannelConfig) -> LinkBudget:
    noise = build("noise", cfg)
    budget = LinkBudget(
        noise,
        carrier_khz=float(cfg.carrier_khz),  # type: ignore[arg-type]
        bandwidth_khz=float(cfg.bandwidth_khz),  # type: ignore[arg-type]
        bitrate_bps=float(cfg.bitrate_bps),  # type: ignore[arg-type]
        modulation=str(cfg.modulation),
        spreading_k=cfg.spreading_k,
    )
    nl = budget.noise_db  # a plug-in noise model's value enters here, once
    if isinstance(nl, bool) or not isinstance(nl, numbers.Real) or not math.isfinite(nl):
        raise ModelError(
            "channel.noise",
            cfg.noise,
            f"band_level_db returned {nl!r}: must be a finite number (dB re 1 uPa^2)",
        )
    return budget


#: slot -> built-in name -> factory of the resolved config
BUILTINS: dict[str, dict[str, Factory]] = {
    "propagation": {
        "none": lambda cfg: NoDelay(),
        "constant": _constant,
        "mackenzie": _mackenzie,
        "sound_speed_profile": _profile,
    },
    "reception": {
        "none": lambda cfg: NoLoss(),
        "bernoulli": lambda cfg: BernoulliLoss(cfg.loss_probability),
        "link_budget": _link_budget,
    },
    "noise": {"wenz": WenzNoise.from_config},
    "mac": {
        "none": lambda cfg: Immediate(),
        "aloha": lambda cfg: Immediate(),
        "aloha_backoff": lambda cfg: AlohaBackoff(cfg.mac_backoff_s or 0.0),
        "carrier_sense": lambda cfg: CarrierSense(cfg.mac_backoff_s or 0.0),
    },
    "duplex": {"full": lambda cfg: FullDuplex(), "half": lambda cfg: HalfDuplex()},
}

#: slot -> the protocol its model implements
PROTOCOLS: dict[str, type] = {
    "propagation": PropagationModel,
    "reception": ReceptionModel,
    "noise": NoiseModel,
    "mac": MediumAccess,
    "duplex": DuplexRule,
}


@contextmanager
def import_permission(allow: bool = True) -> Iterator[None]:
    """Allow import paths in the scenarios loaded and the channels built inside (with
    ``allow=False`` nothing changes: an outer permission still holds)."""
    token = _ALLOW_IMPORT.set(bool(allow) or _ALLOW_IMPORT.get())
    try:
        yield
    finally:
        _ALLOW_IMPORT.reset(token)


def plugin_names() -> list[str]:
    """Names registered in :data:`ENTRY_POINT_GROUP` (read from metadata, nothing imported)."""
    return sorted({ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def is_builtin(model: object) -> bool:
    """Whether ``model`` is an instance of one of uuvnet's own classes (whose outputs need
    no checking on the hot path)."""
    return type(model).__module__.startswith("uuvnet.")


def _allowed(slot: str) -> str:
    """What a slot takes, for messages: the built-ins, the plug-ins, the permission."""
    plugins = ", ".join(plugin_names()) or "none"
    return (
        f"built in: {', '.join(BUILTINS[slot])}; installed plug-ins (entry-point group "
        f"{ENTRY_POINT_GROUP!r}): {plugins}; an import path 'package.module:Name' only with "
        "--allow-import (allow_import=True in Python)"
    )


def _protocol_methods(protocol: type) -> list[str]:
    return [k for k, v in vars(protocol).items() if callable(v) and not k.startswith("_")]


def _check_factory(slot: str, obj: Any, shown: str) -> None:
    """Refuse what is not a model factory before calling it: a class must define the
    slot's methods, anything else must be a Python function taking the config."""
    protocol = PROTOCOLS[slot]
    if isinstance(obj, type):
        missing = [m for m in _protocol_methods(protocol) if not callable(getattr(obj, m, None))]
        if missing:
            raise ValueError(
                f"class {shown} does not implement {protocol.__name__} (no {', '.join(missing)})"
            )
        return
    python_method = inspect.ismethod(obj) and inspect.isfunction(obj.__func__)
    if not (inspect.isfunction(obj) or python_method):  # a classmethod factory is one too
        raise ValueError(
            f"{shown} is a {type(obj).__name__}, not a model class or a Python function "
            "returning one"
        )
    try:
        inspect.signature(obj).bind(None)
    except TypeError:
        raise ValueError(f"{shown} does not take one argument (the channel config)") from None


def _import(path: str) -> Any:
    """The object an import path names (only called with the user's permission)."""
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError("expected an import path 'package.module:Name'")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as e:
        raise ValueError(f"cannot import module {module_name!r} ({e})") from None
    except SystemExit as e:  # a module may not end uuvnet, even a permitted one
        raise ValueError(f"importing module {module_name!r} called sys.exit({e.code!r})") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"module {module_name!r} has no {attr!r}") from None
    return obj


def _plugin(name: str) -> Any:
    """The object the installed plug-in ``name`` registers, or None if there is none."""
    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not found:
        return None
    try:
        return found[0].load()
    except Exception as e:  # a broken installed package: report it on the key
        raise ValueError(f"plug-in {name!r} ({found[0].value}) does not load: {e}") from None


def _trusted(cfg: ChannelConfig) -> frozenset[str]:
    return getattr(cfg, "_trusted_imports", frozenset())


def build(slot: str, cfg: ChannelConfig, allow_import: bool = False) -> Any:
    """The model of ``slot`` for a config resolved by :func:`~uuvnet.acoustics.profiles.resolve`.

    An import path is honoured with ``allow_import``, inside :func:`import_permission`, or
    when the config was checked with permission (:func:`check_channel` marks it, so that
    worker processes build the same models); otherwise nothing is imported."""
    if allow_import and not _ALLOW_IMPORT.get():  # also for the models a model builds
        with import_permission():
            return build(slot, cfg)
    key = f"channel.{slot}"
    name = getattr(cfg, slot)
    builtins = BUILTINS[slot]
    try:
        if name in builtins:
            return builtins[name](cfg)
        if ":" in name:
            if not (allow_import or _ALLOW_IMPORT.get() or name in _trusted(cfg)):
                raise ValueError(f"import paths run code and are not allowed; {_allowed(slot)}")
            factory = _import(name)
            shown = repr(name)
        else:
            factory = _plugin(name)
            if factory is None:
                raise ValueError(f"unknown {slot} model; {_allowed(slot)}")
            shown = f"plug-in {name!r}"
        _check_factory(slot, factory, shown)
        model = factory(cfg)
    except ModelError:
        raise
    except (Exception, SystemExit) as e:  # a user's model may fail in any way: on the key
        raise ModelError(key, name, str(e) or type(e).__name__) from None
    protocol = PROTOCOLS[slot]
    if not isinstance(model, protocol):
        raise ModelError(key, name, f"the object it returns does not implement {protocol.__name__}")
    return model


class ChannelModels:
    """The models of one channel, built from a (resolved) config, and put to work in it:
    a plug-in's outputs are checked where they enter (the built-ins' need no check)."""

    __slots__ = ("cfg", "duplex", "mac", "propagation", "reception")

    def __init__(self, cfg: ChannelConfig, allow_import: bool = False) -> None:
        self.cfg = cfg
        self.propagation: PropagationModel = build("propagation", cfg, allow_import)
        self.reception: ReceptionModel = build("reception", cfg, allow_import)
        self.mac: MediumAccess = build("mac", cfg, allow_import)
        self.duplex: DuplexRule = build("duplex", cfg, allow_import)

    def propagation_at_work(self, medium: Any) -> Delays:
        """The propagation model at work over ``medium`` (its ``positions`` for depths)."""
        cfg = self.cfg
        if is_builtin(self.propagation):
            return Delays(self.propagation, medium, cfg.depth_m)
        check = partial(checked_batch, cfg, "propagation", "delay")
        return Delays(
            self.propagation, medium, cfg.depth_m, check, partial(checked_scalar_delay, cfg)
        )

    def reception_at_work(self, rng: np.random.Generator, nominal_power_db: float) -> Phy:
        """The reception model at work: the source level is ``source_level_db`` at the
        nominal power ``nominal_power_db`` (or the sender's power when it is unset)."""
        sl = self.cfg.source_level_db
        offset = 0.0 if sl is None else float(sl) - float(nominal_power_db)
        if is_builtin(self.reception):
            return Phy(self.reception, rng, offset)
        check = partial(checked_batch, self.cfg, "reception", "packet_error_rate")
        return Phy(self.reception, rng, offset, check)

    def mac_at_work(
        self,
        env: Any,
        rng: np.random.Generator,
        transducers: Mapping[int, Transducer],
        emit: Callable[[int, Any, float, float, float], None],
    ) -> Mac:
        """The MAC at work (a plug-in's first attempts checked; retries always are)."""
        bitrate = float(self.cfg.bitrate_bps)  # type: ignore[arg-type]
        check = partial(checked_time, self.cfg)
        return Mac(env, self.mac, rng, transducers, bitrate, emit, check, not is_builtin(self.mac))


def build_all(cfg: ChannelConfig, allow_import: bool = False) -> ChannelModels:
    """Resolve the profile and build every model (raises :class:`ModelError`)."""
    return ChannelModels(resolve(cfg), allow_import)


def check_channel(cfg: ChannelConfig, allow_import: bool = False) -> None:
    """Build every model once (the noise model too), so that a bad name, path or parameter
    fails before a run starts (raises :class:`ModelError`). With permission the import
    paths it names are recorded on ``cfg``, which carries them to worker processes."""
    allow = allow_import or _ALLOW_IMPORT.get()
    models = build_all(cfg, allow)
    build("noise", models.cfg, allow)
    if allow:
        paths = {getattr(models.cfg, slot) for slot in PROTOCOLS} - set().union(*BUILTINS.values())
        cfg._trusted_imports = frozenset(p for p in paths if ":" in p) | _trusted(cfg)
