"""The information settings: what each agent knows of the others and what that costs.

Every setting is declared once here, as an ``InformationSetting``; the observer
(``callwm.bev.observer``), the runtime and its metering (``callwm.marl``), the link
(``callwm.comm.latent_fusion``), render, the benches, the report and ``compare`` read it
from the registry ``SETTINGS`` (a ``callwm.registry.Registry``) instead of matching
names. ``register_setting`` adds one.

How an agent knows the other vehicles in its BEV (``view``):

- ``own``: its own sensor only (field of view, range, occlusion).
- ``truth``: every vehicle in the BEV window, from ground truth.
- ``relayed``: its own view plus the connected vehicles within its communication range
  and what they see, from ground truth (``bev.oracle_hops`` hops of relaying).
- ``link``: its own view plus what the messages it receives over the V2V link carry:
  with ``latents`` the senders' (z, h), decoded into the ``shared`` channel; with
  ``intentions`` their waypoints, drawn into the ``intentions`` channel. With
  ``bev_across_groups`` (``hetero``) only senders of the receiver's own model group
  (``model.groups``) send it latents; the others send their local BEVs, which it fuses
  (``callwm.comm.hetero_fusion``).

What goes on the air and is metered (``sends``):

- ``nothing``: no bandwidth.
- ``raw_bev``: every connected vehicle whose BEV window can overlap an agent's sends its
  raw C x H x W masks.
- ``raw_bev_heard``: every connected vehicle some agent hears sends its raw masks.
- ``messages``: the encoded messages the V2V link carried (``callwm.comm.codec``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from callwm.errors import ConfigError
from callwm.registry import Registry

View = Literal["own", "truth", "relayed", "link"]
Sends = Literal["nothing", "raw_bev", "raw_bev_heard", "messages"]


@dataclass(frozen=True)
class InformationSetting:
    name: str  # what configs and commands call it (``setting: lsi``)
    label: str  # what tables and figures call it
    view: View  # how the other vehicles in the BEV are known
    intentions: bool  # others' planned waypoints fill the ``intentions`` channel
    sends: Sends  # what goes on the air, and so what is metered
    latents: bool = False  # (view ``link``) messages carry the senders' z and h
    ablation: bool = False  # ``compare`` runs it only when ``--settings`` names it
    bev_across_groups: bool = False  # (with latents) other groups' senders send BEVs

    def __post_init__(self) -> None:
        if self.latents and self.view != "link":
            raise ValueError(f"setting '{self.name}': only a link view carries latents")
        if self.view == "link" and self.sends != "messages":
            raise ValueError(f"setting '{self.name}': a link view sends messages")
        if self.bev_across_groups and not self.latents:
            raise ValueError(f"setting '{self.name}': BEVs go across groups of latents")

    @property
    def one_model(self) -> bool:
        """Its receivers decode every sender's latents with their own model, so every
        agent must share one (``model.groups`` of several groups is refused)."""
        return self.view == "link" and not self.bev_across_groups

    @property
    def ground_truth(self) -> bool:
        """Its BEVs are drawn from ground truth alone (no link, no world model)."""
        return self.view != "link"


SETTINGS: Registry[InformationSetting] = Registry(
    "setting", "setting", "callwm.settings.register_setting"
)


def register_setting(setting: InformationSetting) -> InformationSetting:
    """Add ``setting`` to ``SETTINGS`` under its name (a name is registered once)."""
    return SETTINGS.register(setting.name, setting)


def setting_named(name: str) -> InformationSetting:
    """The registered setting ``name``; an unknown one is a one-line ``ConfigError``."""
    return SETTINGS[name]


def compared_settings() -> list[str]:
    """The settings ``compare`` runs by default: every registered one but the ablations."""
    return [s.name for s in SETTINGS.values() if not s.ablation]


def ground_truth_settings() -> list[str]:
    """The settings whose BEVs ground truth alone draws (render, ``bench bev``)."""
    return [s.name for s in SETTINGS.values() if s.ground_truth]


def setting_names(text: str) -> list[str]:
    """The settings of a comma-separated list (``compare --settings``), each checked."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise ConfigError(f"no setting given; choose from: {SETTINGS.listing()}")
    for name in names:
        setting_named(name)
    return names


for _setting in (
    InformationSetting("local", "Local obs.", "own", intentions=False, sends="nothing"),
    InformationSetting("lss", "LSS", "link", intentions=False, sends="messages", latents=True),
    InformationSetting(
        "lsi", "LSI (CALL)", "link", intentions=True, sends="messages", latents=True
    ),
    InformationSetting("full", "Full obs.", "truth", intentions=True, sends="raw_bev"),
    InformationSetting(
        "oracle", "Oracle sharing", "relayed", intentions=True, sends="raw_bev_heard"
    ),
    InformationSetting(
        "local_wp", "Local obs. + WP", "link", intentions=True, sends="messages", ablation=True
    ),
    InformationSetting(
        "hetero",
        "Hetero (BEV across groups)",
        "link",
        intentions=True,
        sends="messages",
        latents=True,
        ablation=True,
        bev_across_groups=True,
    ),
    InformationSetting(
        "full_nowp", "Full obs. w/o WP", "truth", intentions=False, sends="raw_bev", ablation=True
    ),
):
    register_setting(_setting)
