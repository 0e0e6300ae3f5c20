"""Channel models by name: the built-ins and user models given by import path.

Each slot (``channel.propagation``, ``channel.reception``, ``channel.noise``,
``channel.mac``, ``channel.duplex``) takes a built-in name or an import path
``"package.module:Name"`` (resolved with :mod:`importlib`). A user's ``Name`` is called
with the resolved :class:`~uuvnet.core.config.ChannelConfig` (its own parameters are in
``cfg.model_options``) and must return an object of the slot's protocol. Every problem is
a :class:`ModelError` naming the key.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from uuvnet.acoustics.duplex import DuplexRule, FullDuplex, HalfDuplex
from uuvnet.acoustics.mac import AlohaBackoff, CarrierSense, Immediate, MediumAccess
from uuvnet.acoustics.noise import NoiseModel, WenzNoise
from uuvnet.acoustics.profiles import resolve
from uuvnet.acoustics.propagation import (
    NoDelay,
    PropagationDelay,
    PropagationModel,
    SoundSpeedProfile,
    mackenzie_sound_speed,
)
from uuvnet.acoustics.reception import BernoulliLoss, LinkBudget, NoLoss, ReceptionModel
from uuvnet.core.config import ChannelConfig

__all__ = [
    "BUILTINS",
    "PROTOCOLS",
    "ChannelModels",
    "ModelError",
    "build",
    "build_all",
    "check_channel",
]

Factory = Callable[[ChannelConfig], Any]


class ModelError(ValueError):
    """A channel model that cannot be built: ``key`` is the dotted scenario key."""

    def __init__(self, key: str, value: object, why: str) -> None:
        super().__init__(f"{key} = {value!r}: {why}")
        self.key = key
        self.value = value
        self.why = why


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
    return LinkBudget(
        build("noise", cfg),
        carrier_khz=float(cfg.carrier_khz),  # type: ignore[arg-type]
        bandwidth_khz=float(cfg.bandwidth_khz),  # type: ignore[arg-type]
        bitrate_bps=float(cfg.bitrate_bps),  # type: ignore[arg-type]
        modulation=str(cfg.modulation),
        spreading_k=cfg.spreading_k,
    )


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


def _import(path: str) -> Any:
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError("expected an import path 'package.module:Name'")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as e:
        raise ValueError(f"cannot import module {module_name!r} ({e})") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"module {module_name!r} has no {attr!r}") from None
    if not callable(obj):
        raise ValueError(f"{path!r} is not callable")
    return obj


def build(slot: str, cfg: ChannelConfig) -> Any:
    """The model of ``slot`` for a config resolved by :func:`~uuvnet.acoustics.profiles.resolve`."""
    key = f"channel.{slot}"
    name = getattr(cfg, slot)
    builtins = BUILTINS[slot]
    try:
        if name in builtins:
            return builtins[name](cfg)
        if ":" not in name:
            raise ValueError(
                f"unknown {slot} model; built in: {', '.join(builtins)}, "
                "or an import path 'package.module:Name'"
            )
        model = _import(name)(cfg)
    except ModelError:
        raise
    except Exception as e:  # a user's model may fail in any way: report it on the key
        raise ModelError(key, name, str(e) or type(e).__name__) from None
    protocol = PROTOCOLS[slot]
    if not isinstance(model, protocol):
        raise ModelError(key, name, f"the object it returns does not implement {protocol.__name__}")
    return model


class ChannelModels:
    """The models of one channel, built from a (resolved) config."""

    __slots__ = ("cfg", "duplex", "mac", "propagation", "reception")

    def __init__(self, cfg: ChannelConfig) -> None:
        self.cfg = cfg
        self.propagation: PropagationModel = build("propagation", cfg)
        self.reception: ReceptionModel = build("reception", cfg)
        self.mac: MediumAccess = build("mac", cfg)
        self.duplex: DuplexRule = build("duplex", cfg)


def build_all(cfg: ChannelConfig) -> ChannelModels:
    """Resolve the profile and build every model (raises :class:`ModelError`)."""
    return ChannelModels(resolve(cfg))


def check_channel(cfg: ChannelConfig) -> None:
    """Build every model once (the noise model too), so that a bad name, path or parameter
    fails before a run starts (raises :class:`ModelError`)."""
    models = build_all(cfg)
    build("noise", models.cfg)
