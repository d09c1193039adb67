"""Configuration of the network component: which network, clusters, the acoustic channel and the beacon schedule."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from samarl.configbase import StrictModel


class ChannelConfig(StrictModel):
    """The acoustic link; defaults are the calm sea, docs/communication.md gives the link budget.

    Interfered water (presets/interfered.toml) raises wind and shipping, makes noise bursts more
    frequent and lowers the Rician K factor (a rough surface scatters the surface path).
    """

    carrier_khz: float = Field(25.0, gt=0.0, description="carrier frequency f_c [kHz]")
    bandwidth_khz: float = Field(5.0, gt=0.0, description="receiver band B around f_c [kHz]")
    bit_rate_bps: float = Field(1000.0, gt=0.0, description="modem bit rate R [bit/s]")
    modulation: Literal["bpsk", "bfsk"] = Field(
        "bpsk", description="BER law: BPSK 0.5 erfc(sqrt(Eb/N0)), non-coherent BFSK 0.5 exp(-Eb/N0 / 2)"
    )
    source_level_db: float = Field(
        166.0,
        description="SL [dB re 1 uPa @ 1 m] of a beacon: the lowest (0.25 W) power step of a small "
        "diver/AUV modem whose steps are 166-175 dB",
    )
    spreading_factor: float = Field(1.5, gt=0.0, description="k of TL = k 10 log10(d) + d a(f) (1.5: practical)")
    sound_speed: Literal["mackenzie", "fixed"] = Field(
        "mackenzie",
        description="'mackenzie': Mackenzie (1981) at the water values below; 'fixed': fixed_sound_speed_m_s",
    )
    fixed_sound_speed_m_s: float = Field(1500.0, gt=0.0)
    water_temperature_c: float = Field(10.0, ge=-2.0, le=30.0, description="for Mackenzie's formula")
    salinity_ppt: float = Field(35.0, ge=25.0, le=40.0, description="for Mackenzie's formula")
    sound_speed_depth_m: float = Field(
        50.0, ge=0.0, le=8000.0, description="depth at which Mackenzie's c is taken (isovelocity channel)"
    )
    shipping: float = Field(0.5, ge=0.0, le=1.0, description="shipping activity s of the Coates noise spectrum")
    wind_m_s: float = Field(3.0, ge=0.0, description="wind speed w of the Coates noise spectrum [m/s]")
    multipath_ceiling_db: float | None = Field(
        20.0,
        description="Eb/N0 [dB] the equaliser cannot exceed because of residual multipath interference; "
        "None: noise-limited only",
    )
    fading: Literal["none", "rayleigh", "rician"] = Field(
        "rician", description="per-packet multipath fading of the received power (block fading)"
    )
    rician_k: float = Field(
        4.0, ge=0.0, description="Rician K: power of the direct path over the scattered paths (linear)"
    )
    burst_fraction: float = Field(
        0.02, ge=0.0, lt=1.0, description="stationary share of packets sent during a noise burst (Gilbert-Elliott)"
    )
    burst_mean_packets: float = Field(4.0, ge=1.0, description="mean length of a noise burst, in packets")
    burst_noise_psd_db: float = Field(
        85.0,
        description="median spectral level of the impulsive noise during a burst [dB re 1 uPa^2/Hz], flat over the band",
    )
    burst_noise_spread_db: float = Field(
        8.0, ge=0.0, description="std of the burst level from packet to packet [dB] (log-normal strength)"
    )
    half_duplex: bool = Field(True, description="a node transmitting cannot receive")

    @model_validator(mode="after")
    def _band(self) -> "ChannelConfig":
        if self.bandwidth_khz >= 2.0 * self.carrier_khz:
            raise ValueError(
                f"bandwidth_khz={self.bandwidth_khz} reaches below 0 Hz around carrier_khz={self.carrier_khz}; "
                "need bandwidth_khz < 2 * carrier_khz"
            )
        return self


class ScheduleConfig(StrictModel):
    """Beacon cycle (docs/communication.md): Glo_Request, Loc_Request, Loc_Reply slots, Glo_Reply.

    The acoustic network gives every cluster its own frequency band (FDMA: the modem band split
    into equal sub-bands, each with the same share of the bit rate), so a cluster's TDMA cycle
    holds only its own slots; docs/communication.md gives the numbers.
    """

    cycle_s: float = Field(4.0, gt=0.0, description="length of one beacon cycle [s]")
    loc_reply_slots: int = Field(5, ge=1, le=64, description="Loc_Reply slots per cluster (one per follower)")
    mac: Literal["tdma", "aloha"] = Field(
        "tdma", description="'tdma': the slot table of comms.schedule; 'aloha': every node sends at a random time"
    )
    guard_range_m: float | None = Field(
        None,
        gt=0.0,
        description="longest sender-receiver distance a slot's guard time covers; None: the arena's 3-D diagonal",
    )


class RoleConfig(StrictModel):
    """LC-AUV election and re-election (docs/communication.md)."""

    election_threshold: float = Field(
        0.9,
        gt=0.0,
        lt=1.0,
        description="expected delivery probability above which a link counts in a candidate's link-quality degree",
    )
    silence_cycles: int = Field(
        3, ge=1, description="beacon cycles without a Loc_Request from the LC-AUV before the cluster re-elects"
    )


class AllocationConfig(StrictModel):
    """Balanced Hungarian assignment of AUVs to targets at the cluster head."""

    period_s: float = Field(20.0, gt=0.0, description="periodic re-check of the assignment")
    hysteresis: float = Field(
        0.15, ge=0.0, lt=1.0, description="re-assign only if the cost drops by more than this share"
    )


class PacketLossConfig(StrictModel):
    """Packet loss on top of the acoustic channel, for robustness studies: a fault the channel
    model does not produce by itself (a failing modem, interference from outside the model).

    `uniform`: every reception is lost independently with this probability. `burst`: every
    receiver (each AUV and the USV-GC) goes deaf in spells (a two-state Gilbert-Elliott chain
    stepped once per policy step), which last `burst_mean_cycles` beacon cycles on average and take
    this share of the time in the long run; while deaf it decodes nothing. Both at 0 (the default):
    no extra loss, and no random draws, so the channel is exactly the model's.
    """

    uniform: float = Field(0.0, ge=0.0, lt=1.0, description="probability that any reception is lost")
    burst: float = Field(0.0, ge=0.0, lt=1.0, description="long-run share of time each receiver is deaf")
    burst_mean_cycles: float = Field(3.0, ge=1.0, description="mean length of a deaf spell [beacon cycles]")

    @property
    def active(self) -> bool:
        return self.uniform > 0.0 or self.burst > 0.0


class NetworkConfig(StrictModel):
    kind: Literal["ideal", "acoustic"] = Field(
        "acoustic",
        description="'acoustic': the beacon network over the acoustic channel (comms.acoustic); "
        "'ideal': instant and lossless, the upper bound for ablations",
    )
    max_cluster_size: int = Field(6, ge=1, le=64)
    usv_position_m: tuple[float, float, float] = Field(
        (0.0, 0.0, -2.0),
        description="USV-GC modem position [m]: by default above the arena centre, transducer 2 m below the surface",
    )
    channel: ChannelConfig = ChannelConfig()
    schedule: ScheduleConfig = ScheduleConfig()
    roles: RoleConfig = RoleConfig()
    allocation: AllocationConfig = AllocationConfig()
    loss: PacketLossConfig = PacketLossConfig()

    @model_validator(mode="after")
    def _slots(self) -> "NetworkConfig":
        if self.kind == "ideal" and self.loss.active:
            raise ValueError(
                f"network.loss (uniform={self.loss.uniform}, burst={self.loss.burst}) needs kind='acoustic'; "
                "the ideal network is lossless by definition"
            )
        followers = self.max_cluster_size - 1
        if followers > self.schedule.loc_reply_slots:
            raise ValueError(
                f"max_cluster_size={self.max_cluster_size} needs {followers} Loc_Reply slots per cycle "
                f"but schedule.loc_reply_slots={self.schedule.loc_reply_slots}; "
                "allowed: max_cluster_size <= loc_reply_slots + 1"
            )
        if self.usv_position_m[2] > 0.0:
            raise ValueError(f"usv_position_m={self.usv_position_m}: the modem must be in the water (z <= 0)")
        return self
