"""Scenario configuration: YAML -> validated, frozen dataclasses.

The packaged ``config/scenario.yaml`` is the one source of truth for every number. A user
file (or a list of ``section.key=value`` overrides) is merged over it; keys that do not exist
in the default are errors. Every leaf is checked for type, range and allowed values, and a
bad value raises :class:`ScenarioError` naming the key, the value and what is allowed.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from dataclasses import field
import functools
import math
import os
from pathlib import Path
import re
import sys
import types
import typing
from typing import Any
from typing import Mapping
from typing import Sequence

import yaml

PACKAGE_NAME = 'uav_goal_comm'
DEFAULT_SCENARIO_FILE = 'scenario.yaml'


class _Loader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):
    """SafeLoader that also reads YAML 1.2 floats such as ``5e9`` and ``1.0e6`` as numbers
    (PyYAML's YAML 1.1 resolver would keep them as strings). LibYAML's parser where PyYAML
    has it (its wheels do): the default scenario in 1.7 ms instead of 16 ms, paid by every
    node process and every ``load_scenario``."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'''^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$''', re.X),
    list('-+0123456789.'))


def parse_yaml(text: str) -> Any:
    """Parse YAML text the way scenario files are parsed (safe, YAML 1.2 floats)."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 -- _Loader is a SafeLoader


class ScenarioError(ValueError):
    """A scenario file or override is invalid; the message names the key and the problem."""


def spec(description: str, *, unit: str = '', gt: float | None = None,
         ge: float | None = None, lt: float | None = None, le: float | None = None,
         choices: Sequence[str] | None = None, length: int | None = None,
         min_length: int | None = None, integer_items: bool = False,
         item_length: int | None = None) -> Any:
    """Field metadata for a scenario value: description, unit and the allowed range
    (``item_length``: the length of every item of a list of lists, e.g. 3 for positions)."""
    return field(metadata={
        'description': description, 'unit': unit, 'gt': gt, 'ge': ge, 'lt': lt, 'le': le,
        'choices': tuple(choices) if choices else None, 'length': length,
        'min_length': min_length, 'integer_items': integer_items, 'item_length': item_length,
    })


@dataclass(frozen=True)
class TimingConfig:
    tti_s: float = spec('TTI length T', unit='s', gt=0.0)
    episode_ttis: int = spec('TTIs per episode N', ge=1, le=10_000_000)
    subsamples_per_tti: int = spec('distance sub-samples per TTI L (Eq. 12)', ge=1,
                                   le=100_000)
    repetition_interval_s: float = spec('spacing T_rep of proactive repetitions', unit='s',
                                        gt=0.0)
    command_duration_s: float = spec('execution period tau_E of a decoded command',
                                     unit='s', gt=0.0)


@dataclass(frozen=True)
class GeometryConfig:
    bs_position_m: tuple[float, ...] = spec('BS position (x, y, z)', unit='m', length=3)
    uav_start_m: tuple[float, ...] = spec('UAV start position p_0^U', unit='m', length=3)
    target_start_m: tuple[float, ...] = spec('target start position p_0^TG', unit='m',
                                             length=3)


@dataclass(frozen=True)
class ChannelConfig:
    environment: str = spec('environment preset, a key of `environments`')
    los_model: str = spec('how LoS/NLoS enters the SNR',
                          choices=('per_repetition', 'mean_gain'))
    carrier_hz: float = spec('downlink carrier frequency f^DL', unit='Hz', gt=0.0)
    path_loss_exponent: float = spec('path loss exponent alpha', gt=0.0)
    tx_power_dbm: float = spec('BS transmit power P', unit='dBm', ge=-100.0, le=100.0)
    noise_power_dbm: float = spec('noise power sigma^2', unit='dBm', ge=-250.0, le=100.0)
    snr_threshold_db: float = spec('decoding SNR threshold gamma^th', unit='dB', ge=-50.0,
                                   le=100.0)
    bandwidth_hz: float = spec('C&C bandwidth B^CC', unit='Hz', gt=0.0)
    packet_bytes: int = spec('C&C packet size N^CC', unit='bytes', ge=1, le=10**9)


@dataclass(frozen=True)
class EnvironmentPreset:
    a: float = spec('Al-Hourani parameter a', gt=0.0)
    b: float = spec('Al-Hourani parameter b', gt=0.0)
    eta_los_db: float = spec('mean excess path loss, LoS', unit='dB', ge=0.0, le=100.0)
    eta_nlos_db: float = spec('mean excess path loss, NLoS', unit='dB', ge=0.0, le=100.0)


@dataclass(frozen=True)
class ActionsConfig:
    vx_mps: tuple[float, ...] = spec('allowed x velocities', unit='m/s', min_length=1)
    vy_mps: tuple[float, ...] = spec('allowed y velocities', unit='m/s', min_length=1)
    vz_mps: tuple[float, ...] = spec('allowed z velocities', unit='m/s', min_length=1)
    k_max: tuple[int, ...] = spec('allowed maximum repetition numbers K^max', ge=1,
                                  min_length=1, integer_items=True)


@dataclass(frozen=True)
class GaussMarkovConfig:
    memory: float = spec('Gauss-Markov memory a', ge=0.0, le=1.0)
    sigma_mps: float = spec('stationary speed spread sigma per axis', unit='m/s', ge=0.0)


@dataclass(frozen=True)
class RandomTurnsConfig:
    speed_mps: float = spec('constant target speed', unit='m/s', ge=0.0)
    turn_probability: float = spec('probability of a turn per TTI', ge=0.0, le=1.0)
    max_turn_deg: float = spec('largest turn', unit='deg', ge=0.0, le=180.0)


@dataclass(frozen=True)
class TargetConfig:
    model: str = spec('target mobility model', choices=('gauss_markov', 'random_turns'))
    gauss_markov: GaussMarkovConfig = spec('Gauss-Markov mobility parameters')
    random_turns: RandomTurnsConfig = spec('constant speed with random turns')


@dataclass(frozen=True)
class TaskConfig:
    distance_threshold_m: float = spec('tracking threshold d^th', unit='m', gt=0.0)


@dataclass(frozen=True)
class PControllerConfig:
    kp: float = spec('proportional gain Kp', gt=0.0)
    k_max: int = spec('fixed K^max of the baseline', ge=1)


#: the fleet's slot schedulers (core/fleet.py SCHEDULERS)
SCHEDULER_NAMES = ('round_robin', 'max_error_first', 'goal_aware', 'learned')


@dataclass(frozen=True)
class FleetStartConfig:
    uav_positions_m: tuple[tuple[float, ...], ...] | None = spec(
        'start position of every UAV; null: UAV 0 at p_0^U, the others drawn around it',
        unit='m', min_length=1, item_length=3)
    target_positions_m: tuple[tuple[float, ...], ...] | None = spec(
        'start position of every target; null: p_0^TG plus the offset of its UAV', unit='m',
        min_length=1, item_length=3)
    spread_m: float = spec('radius of the disc the UAVs i >= 1 start in, around p_0^U',
                           unit='m', ge=0.0)


@dataclass(frozen=True)
class AssociationConfig:
    handover_margin_db: float = spec('A3 margin: mean SNR gain a handover needs', unit='dB',
                                     ge=0.0, le=100.0)
    time_to_trigger_ttis: int = spec('A3 time to trigger: TTIs the condition holds after the '
                                     'first, before the handover', ge=0, le=10_000_000)


@dataclass(frozen=True)
class FleetConfig:
    uavs: int = spec('UAV-target pairs M', ge=1, le=100_000)
    base_stations: int = spec('base stations N_BS', ge=1, le=1000)
    base_station_positions_m: tuple[tuple[float, ...], ...] | None = spec(
        'position of every BS; null: one BS at geometry.bs_position_m', unit='m',
        min_length=1, item_length=3)
    slots_per_tti: int | None = spec('repetition slots R per BS per TTI; null: T / T_rep',
                                     ge=1, le=100_000)
    start: FleetStartConfig = spec('start positions')
    association: AssociationConfig = spec('UAV-BS association')
    interference: str = spec('inter-BS interference model', choices=('orthogonal',))
    scheduler: str = spec('slot scheduler', choices=SCHEDULER_NAMES)


@dataclass(frozen=True)
class Scenario:
    seed: int = spec('master seed', ge=0, lt=2**63)
    timing: TimingConfig = spec('time base')
    geometry: GeometryConfig = spec('positions')
    channel: ChannelConfig = spec('downlink channel')
    environments: dict[str, EnvironmentPreset] = spec('environment presets')
    actions: ActionsConfig = spec('action set')
    target: TargetConfig = spec('target trajectory')
    task: TaskConfig = spec('tracking task')
    p_controller: PControllerConfig = spec('P-controller baseline')
    fleet: FleetConfig = spec('many UAVs and base stations (the defaults: one of each)')

    @property
    def environment(self) -> EnvironmentPreset:
        """The preset selected by ``channel.environment``."""
        return self.environments[self.channel.environment]

    @property
    def k_cap(self) -> int:
        """The largest K^max any action may ask for (repetitions drawn per TTI)."""
        return max(self.actions.k_max)

    @property
    def slots_per_tti(self) -> int:
        """R, repetition slots per BS per TTI: ``fleet.slots_per_tti``, or the most that
        start within a TTI ((R - 1) T_rep < T: 10 with T = 1 ms, T_rep = 0.1 ms)."""
        if self.fleet.slots_per_tti is not None:
            return self.fleet.slots_per_tti
        return _slots_in_tti(self.timing)

    @property
    def base_station_positions_m(self) -> tuple[tuple[float, ...], ...]:
        """(x, y, z) of every BS, m (``fleet.base_station_positions_m`` or the one BS)."""
        if self.fleet.base_station_positions_m is not None:
            return self.fleet.base_station_positions_m
        return (self.geometry.bs_position_m,)

    def with_overrides(self, overrides: Mapping[str, Any] | Sequence[str]) -> 'Scenario':
        """A copy with dotted-key overrides applied and validated again."""
        return scenario_from_dict(apply_overrides(self.to_dict(full=True), overrides),
                                  source='overrides')

    def to_dict(self, full: bool = False) -> dict[str, Any]:
        """Plain-Python form (lists, dicts, scalars), e.g. to store next to a checkpoint.

        The ``fleet`` section is left out when it is the packaged default (one UAV, one BS),
        unless ``full``: a single-UAV scenario's dict is then what it was before the fleet
        existed (stored checkpoints and records compare equal), and ``scenario_from_dict``
        reads a dict without it as that default.
        """
        data = _to_plain(self)
        if not full and data['fleet'] == _default_fleet():
            del data['fleet']
        return data

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(full=True), sort_keys=False)


# --------------------------------------------------------------------------------------
# Loading

def default_scenario_path() -> Path:
    """The packaged default scenario file.

    Looked up as an installed ROS package is: through the ament index
    (``ament_index_python``, the prefixes on ``AMENT_PREFIX_PATH``), then in
    ``<sys.prefix>/share/uav_goal_comm/config`` (a pip install), then in the source tree (a
    checkout without either).
    """
    candidates = []
    try:  # ROS's package lookup; not needed (and not installed) for the core alone
        from ament_index_python.packages import get_package_share_directory
        from ament_index_python.packages import PackageNotFoundError
        try:
            share = get_package_share_directory(PACKAGE_NAME)
            candidates.append(Path(share) / 'config' / DEFAULT_SCENARIO_FILE)
        except (PackageNotFoundError, OSError, ValueError):  # not indexed / no prefix path
            pass
    except ImportError:
        pass
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE_NAME / 'config' /
                      DEFAULT_SCENARIO_FILE)
    candidates.append(Path(__file__).resolve().parents[2] / 'config' / DEFAULT_SCENARIO_FILE)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise ScenarioError('default scenario file not found; looked in: ' +
                        ', '.join(str(c) for c in candidates))


def load_scenario(path: str | os.PathLike | None = None,
                  overrides: Mapping[str, Any] | Sequence[str] | None = None) -> Scenario:
    """Load the default scenario, merge ``path`` over it, then apply ``overrides``.

    ``overrides`` is a mapping of dotted keys (``{'channel.environment': 'urban'}``) or a
    list of ``'dotted.key=yaml_value'`` strings as given on a command line.
    """
    base = _read_yaml(default_scenario_path())
    source = 'default scenario'
    if path is not None:
        user = _read_yaml(Path(path))
        source = str(path)
        try:
            base = _merge(base, user, prefix='')
        except ScenarioError as exc:
            raise ScenarioError(f'{source}: {exc}') from None
    if overrides:
        base = apply_overrides(base, overrides)
        source += ' with overrides'
    return scenario_from_dict(base, source=source)


def scenario_from_dict(data: Any, source: str = 'scenario') -> Scenario:
    """Validate a complete plain-Python scenario and build the frozen dataclasses.

    A dict without ``fleet`` (a single-UAV scenario stored before the fleet existed, or by
    ``to_dict``) gets the packaged default fleet section.
    """
    if isinstance(data, dict) and 'fleet' not in data:
        data = {**data, 'fleet': _default_fleet()}
    scenario = _build(Scenario, data, key='', source=source)
    if scenario.channel.environment not in scenario.environments:
        raise ScenarioError(
            f'{source}: channel.environment = {scenario.channel.environment!r} is not a key of '
            f'environments; allowed: {sorted(scenario.environments)}')
    t = scenario.timing
    if t.command_duration_s > t.tti_s * (1 + 1e-12):
        raise ScenarioError(
            f'{source}: timing.command_duration_s = {t.command_duration_s!r} exceeds '
            f'timing.tti_s = {t.tti_s!r}; allowed: 0 < tau_E <= T (a command never outlives '
            f'the next TTI)')
    if t.repetition_interval_s * (scenario.k_cap - 1) >= t.tti_s:
        raise ScenarioError(
            f'{source}: actions.k_max allows {scenario.k_cap} repetitions but '
            f'the last starts at ({scenario.k_cap} - 1) x timing.repetition_interval_s = '
            f'{(scenario.k_cap - 1) * t.repetition_interval_s!r} s, not within one TTI of '
            f'{t.tti_s!r} s; allowed: (max(k_max) - 1) * T_rep < T')
    for axis in ('vx_mps', 'vy_mps', 'vz_mps', 'k_max'):
        values = getattr(scenario.actions, axis)
        if len(set(values)) != len(values) or list(values) != sorted(values):
            raise ScenarioError(f'{source}: actions.{axis} = {list(values)!r} must be strictly '
                                f'increasing (no duplicates)')
    _check_fleet(scenario, source)
    return scenario


def _slots_in_tti(timing: TimingConfig) -> int:
    """The most slots whose start (j - 1) T_rep lies inside the TTI: (R - 1) T_rep < T."""
    slots = math.ceil(timing.tti_s / timing.repetition_interval_s - 1e-9)
    while slots > 1 and (slots - 1) * timing.repetition_interval_s >= timing.tti_s:
        slots -= 1
    return max(slots, 1)


def _check_fleet(scenario: Scenario, source: str) -> None:
    fleet, t = scenario.fleet, scenario.timing
    if fleet.slots_per_tti is not None and \
            (fleet.slots_per_tti - 1) * t.repetition_interval_s >= t.tti_s:
        raise ScenarioError(
            f'{source}: fleet.slots_per_tti = {fleet.slots_per_tti} does not fit a TTI: slot '
            f'{fleet.slots_per_tti} would start at ({fleet.slots_per_tti} - 1) x '
            f'timing.repetition_interval_s = '
            f'{(fleet.slots_per_tti - 1) * t.repetition_interval_s!r} s, not within '
            f'timing.tti_s = {t.tti_s!r} s; allowed: 1..{_slots_in_tti(t)} (or null)')
    positions = fleet.base_station_positions_m
    if positions is None and fleet.base_stations != 1:
        raise ScenarioError(
            f'{source}: fleet.base_stations = {fleet.base_stations} needs '
            f'fleet.base_station_positions_m, a list of {fleet.base_stations} positions '
            f'[x, y, z] (null means the one BS at geometry.bs_position_m)')
    if positions is not None:
        if len(positions) != fleet.base_stations:
            raise ScenarioError(
                f'{source}: fleet.base_station_positions_m has {len(positions)} position(s) '
                f'but fleet.base_stations = {fleet.base_stations}; they must match')
        if len(set(positions)) != len(positions):
            raise ScenarioError(f'{source}: fleet.base_station_positions_m = '
                                f'{[list(p) for p in positions]!r} has duplicate positions')
    for key in ('uav_positions_m', 'target_positions_m'):
        listed = getattr(fleet.start, key)
        if listed is not None and len(listed) != fleet.uavs:
            raise ScenarioError(
                f'{source}: fleet.start.{key} has {len(listed)} position(s) but fleet.uavs = '
                f'{fleet.uavs}; they must match (or null)')


@functools.lru_cache(maxsize=1)
def _default_fleet_cached() -> str:
    fleet = _read_yaml(default_scenario_path()).get('fleet')
    if not isinstance(fleet, dict):
        raise ScenarioError(f'{default_scenario_path()}: the default scenario has no fleet '
                            f'section')
    return yaml.safe_dump(_to_plain(_build(FleetConfig, fleet, 'fleet', 'default scenario')))


def _default_fleet() -> dict[str, Any]:
    """The packaged default ``fleet`` section in plain form (a fresh copy)."""
    return yaml.safe_load(_default_fleet_cached())


def apply_overrides(data: dict[str, Any],
                    overrides: Mapping[str, Any] | Sequence[str]) -> dict[str, Any]:
    """Apply dotted-key overrides to a plain scenario dict (returns a new dict)."""
    data = copy.deepcopy(data)
    if isinstance(overrides, Mapping):
        items = list(overrides.items())
    else:
        items = []
        for text in overrides:
            if not isinstance(text, str) or '=' not in text:
                raise ScenarioError(f'override {text!r} is not of the form section.key=value')
            key, _, raw = text.partition('=')
            try:
                value = parse_yaml(raw)
            except Exception as exc:  # noqa: BLE001 -- see _read_yaml
                raise ScenarioError(
                    f'override {text!r}: value is not valid YAML ({exc})') from None
            items.append((key.strip(), value))
    for key, value in items:
        parts = key.split('.')
        node = data
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node, dict) or part not in node:
                raise ScenarioError(f'override {key!r}: unknown key {".".join(parts[:i + 1])!r}')
            node = node[part]
        if not isinstance(node, dict) or parts[-1] not in node:
            allowed = sorted(node) if isinstance(node, dict) else []
            raise ScenarioError(f'override {key!r}: unknown key; allowed here: {allowed}')
        node[parts[-1]] = value
    return data


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as exc:
        raise ScenarioError(f'cannot read scenario file {path}: {exc.strerror}') from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f'scenario file {path} is not UTF-8 text: {exc}') from None
    try:
        data = parse_yaml(text)
    except Exception as exc:  # noqa: BLE001 -- YAMLError, but also e.g. ValueError of a bad
        # timestamp or RecursionError of absurd nesting: all mean "not a valid document"
        raise ScenarioError(f'scenario file {path} is not valid YAML: '
                            f'{type(exc).__name__}: {exc}') from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(f'scenario file {path}: top level must be a mapping, got '
                            f'{type(data).__name__}')
    return data


def _merge(base: Any, user: Any, prefix: str) -> Any:
    """Merge ``user`` over ``base``; unknown keys are errors (except inside ``environments``,
    where a user may add a preset of their own)."""
    if not isinstance(user, dict):
        return user
    if not isinstance(base, dict):
        where = prefix.rstrip('.') or 'top level'
        raise ScenarioError(f'{where}: expected a value, got a mapping')
    merged = dict(base)
    for key, value in user.items():
        if not isinstance(key, str):
            raise ScenarioError(f'{prefix}{key!r}: keys must be strings')
        if key not in base:
            if prefix == 'environments.':
                merged[key] = value
                continue
            raise ScenarioError(f'unknown key {prefix + key!r}; allowed here: {sorted(base)}')
        merged[key] = _merge(base[key], value, f'{prefix}{key}.')
    return merged


def _build(cls: type, data: Any, key: str, source: str) -> Any:
    where = key or 'top level'
    if not isinstance(data, dict):
        raise ScenarioError(f'{source}: {where} must be a mapping, got {data!r}')
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        raise ScenarioError(f'{source}: unknown key(s) {[_join(key, u) for u in unknown]}; '
                            f'allowed: {sorted(fields)}')
    missing = sorted(set(fields) - set(data))
    if missing:
        raise ScenarioError(f'{source}: missing key(s) {[_join(key, m) for m in missing]}')
    values = {}
    for name, f in fields.items():
        values[name] = _convert(hints[name], data[name], _join(key, name), f.metadata, source)
    return cls(**values)


def _convert(hint: Any, value: Any, key: str, meta: Mapping[str, Any], source: str) -> Any:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in typing.get_args(hint):
        if value is None:
            return None
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        return _convert(inner[0], value, key, meta, source)
    if origin is tuple and typing.get_origin(typing.get_args(hint)[0]) is tuple:
        # a list of lists, e.g. positions [[x, y, z], ...]
        item_meta = {**meta, 'length': meta.get('item_length'), 'min_length': None}
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f'{source}: {key} = {value!r} must be a list of lists of '
                                f'numbers (or null)')
        min_length = meta.get('min_length')
        if min_length is not None and len(value) < min_length:
            raise ScenarioError(f'{source}: {key} = {value!r} must have at least {min_length} '
                                f'item(s)')
        return tuple(_convert(typing.get_args(hint)[0], item, f'{key}[{i}]', item_meta, source)
                     for i, item in enumerate(value))
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, key, source)
    if origin is dict:
        _, value_type = typing.get_args(hint)
        if not isinstance(value, dict) or not value:
            raise ScenarioError(f'{source}: {key} = {value!r} must be a non-empty mapping')
        out = {}
        for name, item in value.items():
            if not isinstance(name, str) or not name:
                raise ScenarioError(f'{source}: {key} has a non-string key {name!r}')
            out[name] = _build(value_type, item, _join(key, name), source)
        return out
    if origin is tuple:
        item_type = int if meta.get('integer_items') else float
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f'{source}: {key} = {value!r} must be a list of numbers')
        length, min_length = meta.get('length'), meta.get('min_length')
        if length is not None and len(value) != length:
            raise ScenarioError(f'{source}: {key} = {value!r} must have exactly {length} items')
        if min_length is not None and len(value) < min_length:
            raise ScenarioError(f'{source}: {key} = {value!r} must have at least {min_length} '
                                f'item(s)')
        return tuple(_scalar(item_type, item, f'{key}[{i}]', meta, source)
                     for i, item in enumerate(value))
    return _scalar(hint, value, key, meta, source)


def _scalar(kind: type, value: Any, key: str, meta: Mapping[str, Any], source: str) -> Any:
    unit = f' {meta["unit"]}' if meta.get('unit') else ''
    if kind is str:
        if not isinstance(value, str):
            raise ScenarioError(f'{source}: {key} = {value!r} must be a string')
        choices = meta.get('choices')
        if choices and value not in choices:
            raise ScenarioError(f'{source}: {key} = {value!r} is not allowed; allowed: '
                                f'{list(choices)}')
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f'{source}: {key} = {value!r} must be a number'
                            f'{" (integer)" if kind is int else ""}{unit and " in" + unit}')
    if kind is int:
        if isinstance(value, float):
            if not value.is_integer():
                raise ScenarioError(f'{source}: {key} = {value!r} must be an integer')
            value = int(value)
    else:
        try:
            value = float(value)
        except OverflowError:
            raise ScenarioError(f'{source}: {key} = {value!r} is too large for a float') from None
        if not math.isfinite(value):
            raise ScenarioError(f'{source}: {key} = {value!r} must be finite')
    checks = {'gt': value > (meta.get('gt') or 0), 'ge': value >= (meta.get('ge') or 0),
              'lt': value < (meta.get('lt') or 0), 'le': value <= (meta.get('le') or 0)}
    for name, ok in checks.items():
        if meta.get(name) is not None and not ok:
            raise ScenarioError(f'{source}: {key} = {value!r}{unit} is out of range; '
                                f'allowed: {" and ".join(_bounds(meta))}{unit}')
    return value


def _bounds(meta: Mapping[str, Any]) -> list[str]:
    out = []
    for name, sym in (('gt', '>'), ('ge', '>='), ('lt', '<'), ('le', '<=')):
        if meta.get(name) is not None:
            out.append(f'{sym} {meta[name]:g}')
    return out


def _join(prefix: str, name: str) -> str:
    return f'{prefix}.{name}' if prefix else name


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {k: _to_plain(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return [_to_plain(v) for v in obj]
    return obj
