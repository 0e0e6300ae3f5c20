"""Channel profiles: named sets of channel keys (docs/model.md §5, docs/channel.md).

``channel.profile`` fills every key of :data:`PROFILE_KEYS` that the scenario leaves unset
(``None``); a key given explicitly wins. Three older keys keep their meaning when the
matching model key is unset: ``temperature_c`` selects ``propagation = "mackenzie"``,
``half_duplex`` selects ``duplex = "half"`` or ``"full"``, and ``mac_backoff_s > 0``
selects ``mac = "aloha_backoff"``, and ``loss_probability > 0`` selects ``reception =
"bernoulli"`` in a profile without loss.

* ``ideal``: no delay, no loss, infinite bit rate: the paper's instantaneous messages.
* ``paper``: the default, propagation delay ``d / 1500 m/s`` only (model §5).
* ``custom``: the same values as ``paper``; a label for hand-set channels.
* ``modem``: an approximation of a WHOI Micro-Modem in its FH-FSK mode: 80 bit/s,
  25 kHz carrier, 5 kHz band (L. Freitag et al., "The WHOI Micro-Modem: an acoustic
  communications and navigation system for multiple platforms", OCEANS 2005; WHOI
  Micro-Modem specification sheet), a source level of 185 dB re 1 uPa at 1 m (the sheet
  gives 180-190 dB depending on the transducer), non-coherent BFSK decided by the link
  budget, half-duplex, colliding packets, ALOHA with a random backoff of up to 5 s.
"""

from __future__ import annotations

import math
from typing import Any

from uuvnet.core.config import ChannelConfig

__all__ = ["PROFILES", "PROFILE_KEYS", "resolve"]

_PAPER: dict[str, Any] = {
    "propagation": "constant",
    "bitrate_bps": math.inf,
    "reception": "bernoulli",
    "source_level_db": 185.0,
    "carrier_khz": 25.0,
    "bandwidth_khz": 5.0,
    "modulation": "bfsk",
    "mac": "none",
    "mac_backoff_s": 0.0,
    "duplex": "full",
    "collisions": False,
}

#: profile name -> value of each profile key
PROFILES: dict[str, dict[str, Any]] = {
    "ideal": {**_PAPER, "propagation": "none", "reception": "none"},
    "paper": dict(_PAPER),
    "custom": dict(_PAPER),
    "modem": {
        **_PAPER,
        "bitrate_bps": 80.0,
        "reception": "link_budget",
        "mac": "aloha_backoff",
        "mac_backoff_s": 5.0,
        "duplex": "half",
        "collisions": True,
    },
}

#: the keys a profile sets (all ``None`` by default in :class:`ChannelConfig`)
PROFILE_KEYS: tuple[str, ...] = tuple(_PAPER)


def resolve(cfg: ChannelConfig) -> ChannelConfig:
    """``cfg`` with every unset profile key filled: explicit keys, older keys, the profile."""
    values = PROFILES[cfg.profile]
    update: dict[str, Any] = {}
    for key in PROFILE_KEYS:
        if getattr(cfg, key) is not None:
            continue
        if key == "propagation" and cfg.temperature_c is not None:
            update[key] = "mackenzie"
        elif key == "duplex" and cfg.half_duplex is not None:
            update[key] = "half" if cfg.half_duplex else "full"
        elif key == "mac" and cfg.mac_backoff_s:
            update[key] = "aloha_backoff"
        elif key == "reception" and cfg.loss_probability > 0 and values[key] == "none":
            update[key] = "bernoulli"
        else:
            update[key] = values[key]
    return cfg.model_copy(update=update) if update else cfg
