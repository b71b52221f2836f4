"""The drivers' own configuration types: a CAN channel and the checks a measured value must pass (pydantic, frozen)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Channel(Strict):
    name: str
    interface: str
    channel: str | int
    fd: bool = False
    bitrate: Annotated[int, Field(gt=0)] = 1_000_000
    data_bitrate: Annotated[int, Field(gt=0)] | None = None
    options: dict[str, object] = Field(default_factory=dict)   # passed to can.Bus as keyword arguments
    messages: Annotated[list[str], Field(min_length=1)]          # DBC messages carried on this channel

    @model_validator(mode="after")
    def _fd(self) -> Channel:
        if self.data_bitrate is not None and not self.fd:
            raise ValueError("data_bitrate is only meaningful with fd: true")
        return self


class Checks(Strict):
    """What a measured value must be to be used (hil.drivers.endpoints.SensorChecks)."""

    tension_min: Annotated[float, Field(allow_inf_nan=False)] = -10.0
    tension_max: PositiveFloat = 500.0
    frozen_ticks: Annotated[int, Field(ge=2)] = 50
    drum_speed_max: PositiveFloat = 60.0
    rejects_to_stop: Annotated[int, Field(ge=1)] = 3
    joint_error_max: PositiveFloat = 1.0
    saturated_ticks_max: Annotated[int, Field(ge=1)] = 100

    @model_validator(mode="after")
    def _range(self) -> Checks:
        if self.tension_min >= self.tension_max:
            raise ValueError("tension_min must be below tension_max")
        return self




class Drives(Strict):
    """The winch drives. `dbc`: the project's own frames (can.dbc), as behind a gateway. `cia402`: CANopen servo drives
    (CiA 402, cyclic synchronous torque) straight on the bus: one node per cable, each on one of can.channels
    (hil.drivers.cia402; emulated drives in the plant, inline or in a process of their own; drives elsewhere, a rig's
    or `hil emulate`'s, only with try_drives_elsewhere)."""

    profile: Literal["dbc", "cia402"] = "dbc"
    node_ids: list[Annotated[int, Field(ge=1, le=127)]] | None = None   # per cable 1..m
    buses: list[str] | None = None                  # the channel (can.channels name) of each cable's drive
    rated_torque_mnm: PositiveFloat | None = None   # 0x6076, mN m: targets, actuals (0x6071, 0x6077) per mille of it
    gear_ratio: PositiveFloat = 1.0                 # motor turns per drum turn
    encoder_counts_per_rev: Annotated[int, Field(gt=0)] | None = None   # 0x6064's counts per motor turn
    eds: str | None = None      # the drives' EDS (CiA 306), relative to the config file: the start-up's objects are
    #                             checked against it before any frame, and the emulated drives take their dictionary
    #                             from it; None: no check, the emulated dictionary built in code
    heartbeat_ms: Annotated[int, Field(ge=1, le=65535)] = 100   # 0x1017 of every drive, and the supervisor's own
    sdo_per_s: Annotated[float, Field(ge=0.0, le=1000.0)] = 10.0  # SDO requests a second per bus while running
    #                                                               (each a request and a reply)
    ceiling: Annotated[float, Field(gt=0.0, le=1.0)] = 0.70     # of each bus's bitrate: classic CAN's practical
    #                                                             limit for bounded latency, not 100 %
    try_drives_elsewhere: bool = False   # cia402 with --plant none (a rig's drives, or hil emulate's): refused unless
    #                                      true; that path is tested against emulated drives in another process, not
    #                                      yet against a commercial drive (docs/rig.md, "CiA 402 drives on a rig")

    @model_validator(mode="after")
    def _cia402(self) -> Drives:
        if self.profile == "cia402":
            missing = [k for k in ("node_ids", "buses", "rated_torque_mnm", "encoder_counts_per_rev")
                       if getattr(self, k) is None]
            if missing:
                raise ValueError(f"profile cia402 needs {', '.join(missing)}")
            if len(self.node_ids) != len(self.buses):
                raise ValueError(f"node_ids ({len(self.node_ids)}) and buses ({len(self.buses)}) must name one drive "
                                 "per cable each")
            pairs = list(zip(self.buses, self.node_ids, strict=True))
            if len(set(pairs)) != len(pairs):
                twice = sorted({p for p in pairs if pairs.count(p) > 1})
                raise ValueError(f"node {twice[0][1]} given twice on {twice[0][0]}: one node id per drive on a bus")
        return self
