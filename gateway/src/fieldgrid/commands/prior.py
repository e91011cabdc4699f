"""``fieldgrid prior``: import a raster into prior tiles, send them to the ECU, list its own.

``import``: a georeferenced raster into prior tiles of the ECU's map frame; ``send``: deliver
them to the ECU over the bus (FG_PriorTile by ETP, FG_PriorAck); ``list``: what it holds.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING

from fieldgrid.commands import CommandParser

if TYPE_CHECKING:
    from fieldgrid.maps.raster_import import ClassTable, RangeLayer
    from fieldgrid.protocol.geodesy import Geodetic
    from fieldgrid.protocol.node import GatewayNode
    from fieldgrid.protocol.priors import PriorReport

    EcuLayers = dict[int, tuple[int, PriorReport, set[tuple[int, int]]]]

ENCODINGS = ("probability8", "log_odds16", "mass8")
"""--encoding's values (docs/maps.md, tile file): the first is the default."""
BITRATE = 250_000
"""The bus bitrate prior send's printed share is of without -b/--bitrate: ISOBUS's."""
BITS_PER_FRAME = 160
"""An extended 8-byte CAN frame with worst-case bit stuffing: the budget the firmware uses."""


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``prior`` subcommand (actions: import)."""
    prior = subparsers.add_parser(
        "prior",
        help="prior maps for the ECU's global layers (import a raster into tiles, send them to "
        "the ECU over the bus, list what it holds)",
        description="Prior maps: tiles of the ECU's global layers made before the machine "
        "drives there (docs/maps.md).",
    )
    actions = prior.add_subparsers(
        dest="action", metavar="ACTION", required=True, parser_class=CommandParser,
        help="import, send or list",
    )
    actions.add_parser(
        "import",
        help="reproject a GeoTIFF / PNG + world file into prior tiles of the map frame",
        description=(
            "Reproject a georeferenced raster (GeoTIFF in any CRS, PNG with a world file, or "
            "any raster GDAL reads) into the ECU's map frame (ENU at the datum) at the layer "
            "resolution and write DIR/tiles/<layer>/prior/<tx>_<ty>.tile. A class raster "
            "(--layers TABLE.toml: nearest pixel) gives each layer of the table; a continuous "
            "one (--layer NAME --range MIN MAX: bilinear) gives one layer. Cells outside the "
            "raster or on nodata stay unknown; only tiles with a known cell are written."
        ),
    ).defer_arguments(_add_import_arguments)
    actions.add_parser(
        "send",
        help="deliver the prior tiles of an import's --out DIR to the ECU over the bus",
        description=(
            "Send every prior tile under DIR/tiles/<layer>/prior/ to the ECU by ETP, one at a "
            "time, each acknowledged by the ECU once written (FG_PriorAck). Resumable: the "
            "ECU's list of each layer is asked first and the tiles it holds are skipped "
            "(--replace sends all). A layer is matched to the ECU's [[global_map.layers]] by "
            "its name's CRC. A tile goes in its run-length form (FGTR) when that is shorter "
            "than the file (--raw: always the file). The summary gives the bytes on the wire "
            "against the raw files, the rate and the share of the bus the transfer took (of "
            "-b/--bitrate, default 250 kbit/s, 160 bits a frame). Exit "
            "status 0 when every tile is stored (docs/maps.md, Delivery over the bus)."
        ),
    ).defer_arguments(_add_send_arguments)
    actions.add_parser(
        "list",
        help="list the prior tiles each of the ECU's global layers holds",
        description=(
            "Ask the ECU for the prior tiles of each of its global layers (FG_Command 5) and "
            "print one line a layer: its index, its name (when --dir names it by the CRC), "
            "the tiles held; --tiles prints them."
        ),
    ).defer_arguments(_add_list_arguments)


def _add_import_arguments(parser: CommandParser) -> None:
    parser.add_argument("raster", type=Path, metavar="FILE",
                        help="the raster (.tif, .png with .pgw/.pngw/.wld, ...)")
    parser.add_argument("--layers", type=Path, metavar="TABLE.toml",
                        help="class raster: the class -> layer table (docs/maps.md)")
    parser.add_argument("--layer", metavar="NAME",
                        help="continuous raster: the layer it becomes (needs --range)")
    parser.add_argument("--range", nargs=2, type=float, metavar=("MIN", "MAX"),
                        help="continuous: values MIN .. MAX map linearly onto --probability "
                        "(clamped beyond; MIN > MAX for a falling ramp)")
    parser.add_argument("--probability", nargs=2, type=float, metavar=("P_LO", "P_HI"),
                        default=None, help="continuous: the probabilities of MIN and MAX "
                        "(default 0.1 0.9)")
    parser.add_argument("--resolution", type=float, required=True, metavar="R",
                        help="the layer's cell size in metres (the ECU's grid resolution)")
    parser.add_argument("--datum", metavar="LAT,LON,HEIGHT",
                        help="the map datum: WGS84 degrees, ellipsoidal metres")
    parser.add_argument("--state-dir", type=Path, metavar="DIR",
                        help="take the datum from the ECU's DIR/map.datum instead")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="write DIR/tiles/<layer>/prior/ (an ECU state directory or a "
                        "folder to copy into one)")
    parser.add_argument("--encoding", default=ENCODINGS[0], metavar="|".join(ENCODINGS),
                        help=f"cell encoding of the tiles (default {ENCODINGS[0]}; mass8 for "
                        "evidence layers)")
    parser.add_argument("--band", type=int, default=1, metavar="N",
                        help="the raster band to read (default 1)")
    parser.add_argument("--crs", metavar="CRS",
                        help="the raster's CRS when it has none or a wrong one (EPSG:32632, "
                        "a WKT or PROJ string)")
    parser.add_argument("--transform", metavar="A,B,C,D,E,F",
                        help="the raster's affine transform when it has none: x = A col + "
                        "B row + C, y = D col + E row + F (C, F: the top-left corner)")
    parser.add_argument("--nodata", type=float, metavar="VALUE",
                        help="a raster value that means no data (default: the raster's own)")
    parser.add_argument("--replace", action="store_true",
                        help="replace the layers' existing prior tiles (others are refused)")
    parser.set_defaults(func=run_import)


def _add_ecu_arguments(parser: CommandParser) -> None:
    from fieldgrid.commands.bus_options import add_bus_arguments, add_node_arguments

    parser.add_argument("--ecu", type=lambda v: int(v, 0), default=None, metavar="ADDR",
                        help="ECU source address (default: the one found on the bus)")
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S",
                        help="seconds to wait for the ECU, a transfer, an ack or a report "
                        "(default 5)")
    add_bus_arguments(parser)
    add_node_arguments(parser)


def _add_send_arguments(parser: CommandParser) -> None:
    parser.add_argument("dir", type=Path, metavar="DIR",
                        help="the --out directory of prior import (holds tiles/)")
    parser.add_argument("--replace", action="store_true",
                        help="send every tile, also those the ECU holds already")
    parser.add_argument("--retries", type=int, default=3, metavar="N",
                        help="sends of a tile after a busy answer, an aborted transfer or no "
                        "ack (default 3)")
    parser.add_argument("--raw", action="store_true",
                        help="send every tile as its file, never the run-length form (an ECU "
                        "of an older version; measuring)")
    _add_ecu_arguments(parser)
    parser.set_defaults(func=run_send)


def _add_list_arguments(parser: CommandParser) -> None:
    parser.add_argument("--dir", type=Path, metavar="DIR",
                        help="name the layers by the CRCs of DIR/tiles/<layer>")
    parser.add_argument("--tiles", action="store_true", help="print every tile (tx, ty)")
    _add_ecu_arguments(parser)
    parser.set_defaults(func=run_list)


def _numbers(text: str, option: str, count: int, form: str) -> list[float]:
    from fieldgrid.errors import InvalidValueError

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise InvalidValueError(f"{option} {text!r}: use {form}")
    return values


def _datum(args: argparse.Namespace) -> Geodetic:
    from fieldgrid.errors import InvalidValueError
    from fieldgrid.maps.raster_import import DATUM_FILE, check_datum, read_datum_file
    from fieldgrid.protocol.geodesy import Geodetic

    if args.datum is not None and args.state_dir is not None:
        raise InvalidValueError("--datum and --state-dir both give the datum: pass one")
    if args.datum is not None:
        lat, lon, height = _numbers(args.datum, "--datum", 3,
                                    "LAT,LON,HEIGHT in degrees and metres, e.g. 48.1,11.5,520")
        return check_datum(Geodetic(lat, lon, height), "--datum")
    if args.state_dir is not None:
        return read_datum_file(args.state_dir / DATUM_FILE)
    raise InvalidValueError(
        "no datum: pass --datum LAT,LON,HEIGHT or --state-dir DIR (the ECU's map.datum)"
    )


def _rules(args: argparse.Namespace) -> ClassTable | RangeLayer:
    from fieldgrid.errors import InvalidValueError
    from fieldgrid.maps.raster_import import DEFAULT_P_RANGE, RangeLayer, load_class_table
    from fieldgrid.maps.tiles import check_layer_name

    if args.layers is not None:
        if args.layer is not None or args.range is not None or args.probability is not None:
            raise InvalidValueError("--layers (a class raster) takes no --layer, --range or "
                                    "--probability (a continuous raster's)")
        return load_class_table(args.layers)
    if args.layer is None:
        raise InvalidValueError("what is the raster? pass --layers TABLE.toml (classes) or "
                                "--layer NAME --range MIN MAX (continuous values)")
    if args.range is None:
        raise InvalidValueError(f"--layer {args.layer}: pass --range MIN MAX too (the values "
                                "that map onto --probability)")
    check_layer_name(args.layer)
    p_lo, p_hi = args.probability or DEFAULT_P_RANGE
    return RangeLayer(args.layer, args.range[0], args.range[1], p_lo, p_hi)


def run_import(args: argparse.Namespace) -> int:
    """Check every option, import, print the summary."""
    from fieldgrid.errors import InvalidValueError
    from fieldgrid.maps.raster_import import RasterOptions, import_raster
    from fieldgrid.maps.tiles import Encoding

    if args.encoding not in ENCODINGS:
        raise InvalidValueError(
            f"--encoding {args.encoding}: unknown; use one of {', '.join(ENCODINGS)}"
        )
    encoding = Encoding.from_label(args.encoding)
    rules = _rules(args)
    datum = _datum(args)
    out_datum = args.out / "map.datum"
    if args.state_dir is None and out_datum.is_file():  # --out is a state dir with its datum
        from fieldgrid.maps.raster_import import read_datum_file

        theirs = read_datum_file(out_datum)
        if theirs != datum:
            raise InvalidValueError(
                f"--datum {args.datum}: {out_datum} holds another datum ({theirs.latitude_deg}, "
                f"{theirs.longitude_deg}, {theirs.height_m}); pass --state-dir {args.out}"
            )
    transform = None
    if args.transform is not None:
        a, b, c, d, e, f = _numbers(args.transform, "--transform", 6,
                                    "A,B,C,D,E,F: x = A col + B row + C, y = D col + E row + F")
        transform = (a, b, c, d, e, f)
    options = RasterOptions(band=args.band, crs=args.crs, transform=transform,
                            nodata=args.nodata)
    summary = import_raster(args.raster, rules, resolution_m=args.resolution, datum=datum,
                            out_dir=args.out, encoding=encoding, options=options,
                            replace=args.replace)
    print(f"prior import: {args.raster} ({summary.crs}) -> {args.out}/tiles, "
          f"{summary.resolution_m:g} m cells, {summary.encoding.label}, datum "
          f"{datum.latitude_deg:.9f}, {datum.longitude_deg:.9f}, {datum.height_m:.2f} m")
    for layer in summary.layers:
        print(f"prior import: layer {layer.name}: {layer.tiles} tiles, {layer.known_cells} known "
              f"cells ({layer.known_cells * summary.resolution_m ** 2 / 1e4:.2f} ha), "
              f"{layer.bytes} bytes")
    total = sum(s.bytes for s in summary.layers)
    removed = f", {summary.removed} old tiles removed" if summary.removed else ""
    print(f"prior import: {sum(s.tiles for s in summary.layers)} tiles, {total} bytes in "
          f"{summary.seconds:.2f} s{removed}")
    return 0


def _local_tiles(root: Path) -> dict[str, list[tuple[int, int, Path]]]:
    """Every prior tile file under ``root/tiles``, by layer: (tx, ty, path), checked."""
    import re

    from fieldgrid.errors import InvalidValueError
    from fieldgrid.maps.raster_import import TILE_INDEX_MAX, TILE_INDEX_MIN
    from fieldgrid.maps.tiles import Kind, TileFormatError, decode_tile

    tiles_dir = root / "tiles"
    if not tiles_dir.is_dir():
        raise InvalidValueError(f"{root}: no tiles/ folder (the --out DIR of prior import)")
    name = re.compile(r"(-?\d+)_(-?\d+)\.tile")
    out: dict[str, list[tuple[int, int, Path]]] = {}
    for layer_dir in sorted(p for p in tiles_dir.iterdir() if p.is_dir()):
        found = []
        for path in sorted((layer_dir / "prior").glob("*.tile")):
            m = name.fullmatch(path.name)
            if m is None:
                continue
            try:
                tile = decode_tile(path.read_bytes(), layer_dir.name)
            except TileFormatError as exc:
                raise InvalidValueError(f"{path}: {exc}") from None
            if tile.kind is not Kind.PRIOR or (tile.tx, tile.ty) != (int(m[1]), int(m[2])):
                raise InvalidValueError(f"{path}: not the prior tile its name says")
            if not (TILE_INDEX_MIN <= tile.tx <= TILE_INDEX_MAX
                    and TILE_INDEX_MIN <= tile.ty <= TILE_INDEX_MAX):
                raise InvalidValueError(f"{path}: tile index beyond int16 (the bus carries "
                                        "int16)")
            found.append((tile.tx, tile.ty, path))
        if found:
            out[layer_dir.name] = found
    return out


def _ecu_layers(node: GatewayNode, ecu: int, timeout: float) -> EcuLayers:
    """The ECU's global layers: layer CRC -> (index, first report, tiles held)."""
    from fieldgrid.protocol.priors import MAX_GLOBAL_LAYERS, STATUS_NO_LAYER, list_layer

    layers: EcuLayers = {}
    for index in range(MAX_GLOBAL_LAYERS):
        report, held = list_layer(node, ecu, index, timeout=timeout)
        if report.status == STATUS_NO_LAYER:
            break
        layers[report.layer_crc] = (index, report, held)
    return layers


def _plan_send(args: argparse.Namespace, node: GatewayNode, ecu: int,
               local: dict[str, list[tuple[int, int, Path]]]) -> list[tuple[str, int, int, Path]]:
    """The tiles to send: those the ECU lacks (all with --replace); one line a layer."""
    from fieldgrid.maps.tiles import layer_crc
    from fieldgrid.protocol.priors import STATUS_NO_DATUM, PriorDeliveryError

    ecu_layers = _ecu_layers(node, ecu, args.timeout)
    todo: list[tuple[str, int, int, Path]] = []
    for name, tiles in local.items():
        crc = layer_crc(name)
        if crc not in ecu_layers:
            raise PriorDeliveryError(
                f"layer {name}: ECU 0x{ecu:02X} has no global layer of that name (CRC "
                f"0x{crc:08X}; its layers' CRCs: "
                f"{', '.join(f'0x{c:08X}' for c in ecu_layers) or 'none'})")
        index, report, held = ecu_layers[crc]
        if report.status == STATUS_NO_DATUM:
            raise PriorDeliveryError(f"ECU 0x{ecu:02X}: its tile store is not open yet (no "
                                     "datum: no configured origin, no GNSS fix)")
        missing = [(tx, ty, p) for tx, ty, p in tiles if args.replace or (tx, ty) not in held]
        print(f"prior send: layer {name} (ECU layer {index}): {len(tiles)} tiles, "
              f"{len(tiles) - len(missing)} held by the ECU, {len(missing)} to send")
        todo.extend((name, tx, ty, p) for tx, ty, p in missing)
    return todo


def _deliver(args: argparse.Namespace, node: GatewayNode, ecu: int, wire: bytes,
             what: str) -> int:
    """Send one FG_PriorTile until stored (``--retries``); the acks it took (bus frames).

    Raises:
        PriorDeliveryError: naming ``what`` and why, when it is not stored.
    """
    import time

    from fieldgrid.protocol.priors import RETRIED, STORED, PriorDeliveryError, send_tile

    acks = 0
    ack = None
    problem = ""
    for _ in range(1 + max(0, args.retries)):
        try:
            ack = send_tile(node, ecu, wire, timeout=args.timeout)
        except PriorDeliveryError as exc:
            ack, problem = None, str(exc)
            continue
        acks += 1
        if ack.result not in RETRIED:
            break
        problem = ack.text
        time.sleep(0.05)
    if ack is None or ack.result != STORED:
        why = ack.text if ack is not None and ack.result not in RETRIED else problem
        raise PriorDeliveryError(f"{what}: {why}")
    return acks


def run_send(args: argparse.Namespace) -> int:
    """Send the tiles the ECU lacks (all with --replace); 0 when every one is stored."""
    import time

    from rich.console import Console
    from rich.progress import (
        BarColumn,
        DownloadColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
        TransferSpeedColumn,
    )

    from fieldgrid.commands.bus_options import (
        bus_config_from_namespace,
        node_options_from_namespace,
        open_bus_from_namespace,
    )
    from fieldgrid.errors import InvalidValueError
    from fieldgrid.maps.wire import RUN_MAGIC, wire_form
    from fieldgrid.protocol.node import GatewayNode
    from fieldgrid.protocol.priors import find_ecu

    # python-can's -b/--bitrate (the adapter's, add_bus_arguments, or its config's bitrate) is
    # also the bus the printed share is of; without one, ISOBUS's 250 kbit/s
    bitrate = int(bus_config_from_namespace(args).get("bitrate") or BITRATE)
    if bitrate <= 0:
        raise InvalidValueError(f"--bitrate {bitrate}: must be a positive bit rate")
    local = _local_tiles(args.dir)
    if not local:
        print(f"prior send: {args.dir}/tiles holds no prior tiles")
        return 0
    options = node_options_from_namespace(args)
    with GatewayNode(open_bus_from_namespace(args), options=options, purpose="prior") as node:
        ecu = find_ecu(node, args.ecu, args.timeout)
        todo = _plan_send(args, node, ecu, local)
        total_bytes = sum(p.stat().st_size for _, _, _, p in todo)
        started = time.monotonic()
        with node.lock:
            frames_before = node.core.sender.frames_sent + node.core.sender.frames_received
        sent_bytes = wire_bytes = run_length = acks = 0
        with Progress(
            TextColumn("[bold]prior send"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("tiles"),
            DownloadColumn(),
            TransferSpeedColumn(),
            TimeRemainingColumn(),
            TextColumn("{task.fields[wire]}"),
            console=Console(stderr=True),
            transient=True,
        ) as bar:
            task = bar.add_task("tiles", total=len(todo), wire="")
            bytes_task = bar.add_task("bytes", total=total_bytes, visible=False, wire="")
            for name, tx, ty, path in todo:
                data = path.read_bytes()
                wire = data if args.raw else wire_form(data)
                acks += _deliver(args, node, ecu, wire, f"{path} (layer {name}, tile {tx}, {ty})")
                sent_bytes += len(data)
                wire_bytes += len(wire)
                run_length += wire[:4] == RUN_MAGIC
                bar.update(task, advance=1,
                           wire=f"wire {wire_bytes / 1000:.1f} kB of {sent_bytes / 1000:.1f} kB "
                           f"raw ({100 * wire_bytes / sent_bytes:.0f} %)")
                bar.update(bytes_task, advance=len(data))
        seconds = time.monotonic() - started
        with node.lock:
            frames = (node.core.sender.frames_sent + node.core.sender.frames_received
                      - frames_before + acks)
    for line in send_summary(tiles=len(todo), raw_bytes=sent_bytes, wire_bytes=wire_bytes,
                             run_length=run_length, frames=frames, seconds=seconds,
                             bitrate=bitrate, ecu=ecu):
        print(line)
    return 0


def send_summary(*, tiles: int, raw_bytes: int, wire_bytes: int, run_length: int, frames: int,
                 seconds: float, bitrate: int, ecu: int) -> list[str]:
    """``prior send``'s closing lines: what was stored, what it cost on the wire, the rate.

    ``frames`` are the frames the transfers took on the bus, as counted: those the gateway's
    sender sent (RTS, DPO, every DT, an abort) plus those of the ECU it received (CTS, the
    CTS(0) holds, EoMA, Abort, FG_PriorAck); the share of the bus is ``frames`` x 160 bits (an
    extended 8-byte frame, worst-case stuffing, the firmware's budget) over ``seconds`` x
    ``bitrate``. kB/s and tiles/s are of the tiles stored (raw bytes) and of the wire.
    """
    per_s = 1.0 / seconds if seconds > 0 else 0.0
    share = 100.0 * frames * BITS_PER_FRAME * per_s / bitrate
    ratio = f"{100 * wire_bytes / raw_bytes:.1f} % of the raw" if raw_bytes else "nothing"
    return [
        f"prior send: {tiles} tiles, {raw_bytes} bytes stored by ECU 0x{ecu:02X} in "
        f"{seconds:.1f} s ({raw_bytes * per_s / 1000:.1f} kB/s, {tiles * per_s:.2f} tiles/s)",
        f"prior send: on the wire {wire_bytes} bytes, {ratio} ({run_length} tiles run-length, "
        f"{tiles - run_length} raw), {wire_bytes * per_s / 1000:.1f} kB/s; {frames} frames, "
        f"{share:.1f} % of {bitrate / 1000:g} kbit/s (160 bits a frame)",
    ]


def run_list(args: argparse.Namespace) -> int:
    """One line per ECU global layer: index, name, CRC, tiles held."""
    from fieldgrid.commands.bus_options import node_options_from_namespace, open_bus_from_namespace
    from fieldgrid.maps.tiles import layer_crc
    from fieldgrid.protocol.node import GatewayNode
    from fieldgrid.protocol.priors import STATUS_NO_DATUM, find_ecu

    names: dict[int, str] = {}
    if args.dir is not None and (args.dir / "tiles").is_dir():
        names = {layer_crc(p.name): p.name for p in (args.dir / "tiles").iterdir() if p.is_dir()}
    options = node_options_from_namespace(args)
    with GatewayNode(open_bus_from_namespace(args), options=options, purpose="prior") as node:
        ecu = find_ecu(node, args.ecu, args.timeout)
        layers = _ecu_layers(node, ecu, args.timeout)
    if not layers:
        print(f"prior list: ECU 0x{ecu:02X} has no global layers")
    for crc, (index, report, held) in layers.items():
        name = names.get(crc, "?")
        state = " (store not open: no datum yet)" if report.status == STATUS_NO_DATUM else ""
        print(f"prior list: ECU 0x{ecu:02X} layer {index} {name} (CRC 0x{crc:08X}): "
              f"{len(held)} prior tiles{state}")
        if args.tiles:
            for tx, ty in sorted(held):
                print(f"  {tx} {ty}")
    return 0
