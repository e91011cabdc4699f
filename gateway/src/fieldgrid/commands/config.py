"""``fieldgrid config get|set|dump|diff|load``: the ECU's configuration over CANopen SDO."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fieldgrid.commands import CommandParser

if TYPE_CHECKING:
    from fieldgrid.protocol.config_node import EcuConfig, WriteResult
    from fieldgrid.protocol.config_objects import ConfigKey, Value

DEFAULT_NODE_ID = 16
"""canopen.node_id's default (docs/canopen.md)."""
ACTIONS = {
    "get": "print keys' values (KEY... or a table: pose, j1939.name)",
    "set": "write KEY=VALUE... after the unlock; each accepted or refused in words",
    "dump": "read every key and write a TOML file fieldgridd reads",
    "diff": "print where a TOML file's values differ from the ECU's (exit 1 when any do)",
    "load": "write every key whose value in a TOML file differs; stop at the first refusal",
    "sensor": "print the [[canopen.sensors]] table for a sensor from its EDS (offline, no bus)",
}


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``config`` subcommand."""
    config = subparsers.add_parser(
        "config",
        help="read and write the ECU's configuration over CANopen SDO (on the sensor bus)",
        description=(
            "The ECU's configuration keys (pose.max_speed_mps, ...) over CANopen SDO on the "
            "sensor bus, fieldgridd running with canopen.enabled = true and a --sensor "
            "channel. Writes need the machine to stand still; every written key takes effect "
            "at the next start of fieldgridd (docs/canopen.md)."
        ),
    )
    actions = config.add_subparsers(
        dest="action", metavar="ACTION", required=True, parser_class=CommandParser,
        help=", ".join(ACTIONS),
    )
    for name, text in ACTIONS.items():
        actions.add_parser(name, help=text, description=text[0].upper() + text[1:] + ".") \
            .defer_arguments(_add_sensor_arguments if name == "sensor" else _add_arguments)


def _add_sensor_arguments(parser: CommandParser) -> None:
    parser.add_argument("eds", type=Path, metavar="EDS", help="the sensor's EDS (or DCF) file")
    parser.add_argument("--node-id", type=int, required=True, metavar="N",
                        help="the sensor's node id (1..127; resolves $NODEID in the EDS)")
    parser.add_argument("--kind", choices=("inclinometer", "distance"), default=None,
                        help="default: from 1000h's device profile (CiA 410 inclinometer, "
                        "CiA 404 distance)")
    parser.add_argument("--tpdo", type=int, choices=range(1, 5), default=1, metavar="1..4",
                        help="the TPDO the ECU takes (1800h/1A00h + n - 1; default 1)")
    parser.add_argument("--ultrasonic-sensor", type=int, default=None, metavar="K",
                        help="distance: the [[ultrasonic.sensors]] index of its cone (default 0)")
    parser.add_argument("--distance-object", default=None, metavar="INDEX:SUB",
                        help="distance: the object of the distance, hex (default 9130:1)")
    parser.add_argument("--heartbeat-timeout-ms", type=int, default=None, metavar="MS",
                        help="default: 3 x the EDS's 1017h (at least 300), left out when 0")
    parser.set_defaults(func=run_sensor)


def run_sensor(args: argparse.Namespace) -> int:
    """Print the table, or the reason there is none on stderr (exit 2)."""
    from fieldgrid.protocol.sensor_eds import (
        SensorEdsError,
        SensorOptions,
        parse_object,
        sensor_table,
    )

    try:
        options = SensorOptions(
            node_id=args.node_id, kind=args.kind, tpdo=args.tpdo,
            ultrasonic_sensor=args.ultrasonic_sensor,
            distance_object=None if args.distance_object is None
            else parse_object(args.distance_object),
            heartbeat_timeout_ms=args.heartbeat_timeout_ms,
        )
        table = sensor_table(args.eds, options)
    except SensorEdsError as exc:
        print(f"fieldgrid config sensor: error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(table)
    return 0


def _add_arguments(parser: CommandParser) -> None:
    from fieldgrid.commands.bus_options import add_bus_arguments

    action = parser.prog.split()[-1]
    if action == "get":
        parser.add_argument("keys", nargs="+", metavar="KEY",
                            help="a key (pose.max_speed_mps) or a table (pose, j1939.name)")
    elif action == "set":
        parser.add_argument("assignments", nargs="+", metavar="KEY=VALUE",
                            help="e.g. pose.max_speed_mps=12.5 lidar.model=full "
                            "implement.section_widths_m='[3, 3]'")
    elif action == "dump":
        parser.add_argument("-o", "--output", type=Path, default=None, metavar="FILE",
                            help="write the TOML here (default: standard output)")
        parser.add_argument("--base", type=Path, default=None, metavar="FILE",
                            help="a configuration file whose keys the dictionary does not hold "
                            "(the arrays of tables, [[grid.layers]] ...) go into the dump")
    else:
        parser.add_argument("file", type=Path, metavar="FILE", help="a fieldgridd TOML file")
    parser.add_argument("--node-id", type=int, default=DEFAULT_NODE_ID, metavar="N",
                        help=f"the ECU's canopen.node_id (default {DEFAULT_NODE_ID})")
    parser.add_argument("--timeout", type=float, default=2.0, metavar="S",
                        help="seconds to wait for each SDO answer (default 2)")
    add_bus_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Open the sensor bus, reach the node, run the action."""
    import logging

    from fieldgrid.commands.bus_options import bus_config_from_namespace
    from fieldgrid.errors import InvalidValueError
    from fieldgrid.protocol.bus import open_bus
    from fieldgrid.protocol.config_node import EcuConfig

    if not 1 <= args.node_id <= 127:  # CiA 301 node ids
        raise InvalidValueError(f"--node-id {args.node_id}: a CANopen node id is 1..127")
    if args.timeout <= 0:
        raise InvalidValueError(f"--timeout {args.timeout}: give a positive number of seconds")
    # The errors are this command's lines; canopen would log each a second time.
    logging.getLogger("canopen").setLevel(logging.CRITICAL)
    config = bus_config_from_namespace(args)
    where = " ".join(str(config[k]) for k in ("interface", "channel") if config.get(k))
    # Checked before the bus opens: a bad command line writes nothing.
    planned = _plan(args)
    with EcuConfig(open_bus(config), args.node_id, args.timeout, f"bus {where}") as ecu:
        return int(ACTION_RUNS[args.action](args, ecu, planned))


def _plan(args: argparse.Namespace) -> Any:
    """What the action needs from the command line or files, checked against the EDS."""
    from fieldgrid.protocol.config_objects import config_keys, read_toml

    keys = config_keys()
    if args.action == "get":
        return [_select(keys, name) for name in args.keys]
    if args.action == "set":
        return [_assignment(keys, text) for text in args.assignments]
    if args.action == "dump":
        return None if args.base is None else read_toml(args.base)
    return _file_values(keys, args.file)


def _select(keys: dict[str, ConfigKey], name: str) -> list[ConfigKey]:
    from fieldgrid.errors import InvalidValueError

    if name in keys:
        return [keys[name]]
    table = [k for k in keys.values() if k.key.startswith(name + ".")]
    if not table:
        raise InvalidValueError(f"{name}: no such configuration key or table in the ECU's "
                                "dictionary (keys look like pose.max_speed_mps)")
    return table


def _assignment(keys: dict[str, ConfigKey], text: str) -> tuple[ConfigKey, Value]:
    from fieldgrid.errors import InvalidValueError

    name, equals, value = text.partition("=")
    if not equals:
        raise InvalidValueError(f"{text!r}: write KEY=VALUE, e.g. pose.max_speed_mps=12.5")
    key = _select(keys, name.strip())
    if len(key) != 1:
        raise InvalidValueError(f"{name}: a table; set its keys one by one")
    return key[0], key[0].parse(value.strip(), ranged=False)  # the ECU's words


def _file_values(keys: dict[str, ConfigKey], path: Path) -> dict[str, Value]:
    """The dictionary's keys a file sets, checked; the arrays of tables are left out."""
    from fieldgrid.errors import InvalidValueError
    from fieldgrid.protocol.config_objects import is_array_of_tables, read_toml

    values: dict[str, Value] = {}
    unknown = []
    for name, value in read_toml(path).items():
        if name in keys:
            values[name] = keys[name].check(value)
        elif not is_array_of_tables(value):
            unknown.append(name)
    if unknown:
        raise InvalidValueError(f"{path}: not in the ECU's dictionary: {', '.join(unknown)}")
    return values


def _get(args: argparse.Namespace, ecu: EcuConfig, selected: list[list[ConfigKey]]) -> int:
    for keys in selected:
        for key in keys:
            print(f"{key.key} = {key.with_unit(ecu.read(key))}")
    return 0


def _set(args: argparse.Namespace, ecu: EcuConfig,
         assignments: list[tuple[ConfigKey, Value]]) -> int:
    ecu.unlock()
    results = [ecu.write(key, value) for key, value in assignments]
    for result in results:
        print(result.text(ecu.keys))
    _restart_note(ecu, results)
    return 1 if any(r.refused for r in results) else 0


def _restart_note(ecu: EcuConfig, results: list[WriteResult]) -> None:
    if any(r.refused is None for r in results) and ecu.restart_required():
        print("restart needed: the ECU runs the old values until fieldgridd restarts "
              "(systemctl restart fieldgridd when parked)")


def _read_with_progress(ecu: EcuConfig, keys: list[ConfigKey]) -> dict[str, Value | None]:
    from rich.console import Console
    from rich.progress import Progress

    console = Console(file=sys.stderr)
    if not console.is_terminal:
        return ecu.read_all(keys)
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task(f"reading node {ecu.node_id}", total=len(keys))
        return ecu.read_all(keys, lambda n: bar.update(task, completed=n))


def _dump(args: argparse.Namespace, ecu: EcuConfig, base: dict[str, Any] | None) -> int:
    from fieldgrid.errors import check_output_path
    from fieldgrid.protocol.config_objects import ARRAYS_OF_TABLES_NOTE, to_toml

    out = None if args.output is None else check_output_path(args.output)
    values: dict[str, Any] = dict(_read_with_progress(ecu, list(ecu.keys.values())))
    header = [f"# fieldgridd configuration read from CANopen node {ecu.node_id} on {ecu.where}\n"]
    if base is None:
        header.append(ARRAYS_OF_TABLES_NOTE)
    else:
        header.append(f"# keys the ECU's dictionary does not hold: from {args.base}\n")
        values.update({k: v for k, v in base.items() if k not in ecu.keys})
    text = to_toml(values, header)
    if out is None:
        sys.stdout.write(text)
    else:
        out.write_text(text, encoding="utf-8")
        print(f"{len(ecu.keys)} keys read from node {ecu.node_id} written to {out}",
              file=sys.stderr)
    return 0


def _differences(ecu: EcuConfig, wanted: dict[str, Value]
                 ) -> list[tuple[ConfigKey, Value | None, Value]]:
    keys = [ecu.keys[name] for name in wanted]
    now = _read_with_progress(ecu, keys)
    # the wanted value as a read would give it back ("" of a key that defaults to "" is unset)
    return [(k, now[k.key], wanted[k.key]) for k in keys
            if now[k.key] != k.decode(k.encode(wanted[k.key]))]


def _diff(args: argparse.Namespace, ecu: EcuConfig, wanted: dict[str, Value]) -> int:
    differences = _differences(ecu, wanted)
    for key, now, value in differences:
        print(f"{key.key}: ECU {key.with_unit(now)}, {args.file.name} {key.with_unit(value)}")
    print(f"{len(differences)} of {len(wanted)} keys in {args.file} differ from node "
          f"{ecu.node_id}", file=sys.stderr)
    return 1 if differences else 0


def _load(args: argparse.Namespace, ecu: EcuConfig, wanted: dict[str, Value]) -> int:
    from fieldgrid.errors import FieldgridError

    differences = _differences(ecu, wanted)
    if not differences:
        print(f"nothing to write: node {ecu.node_id} holds {args.file}'s {len(wanted)} values")
        return 0
    ecu.unlock()
    results = []
    for n, (key, _, value) in enumerate(differences, 1):
        result = ecu.write(key, value)
        results.append(result)
        print(f"[{n}/{len(differences)}] {result.text(ecu.keys)}", flush=True)
        if result.refused is not None:
            written = [r.key for r in results[:-1]]
            rest = [k.key for k, _, _ in differences[n:]]
            _restart_note(ecu, results)
            raise FieldgridError(
                f"load stopped at {key.key}, refused: {result.refused.words}; "
                + ("1 key written before it stays written" if len(written) == 1 else
                   f"{len(written)} keys written before it stay written")
                + (f" ({', '.join(written)})" if written else "")
                + f", {len(rest)} not written"
            )
    _restart_note(ecu, results)
    return 0


ACTION_RUNS: dict[str, Any] = {
    "get": _get, "set": _set, "dump": _dump, "diff": _diff, "load": _load,
}
