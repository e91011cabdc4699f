"""GPIO on a real gpio-sim chip: the libgpiod backend, start-up errors, and the daemon reacting
to the simulated work switch while its LED and watchdog lines toggle.

The chip is made through configfs (the VM runner loads the gpio-sim module it builds out of
tree). Lines: 0 WORK (input, active low: a switch to ground), 1 LED, 2 WDOG.
"""

from __future__ import annotations

import subprocess
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest

from conftest import Daemon
from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.sim.geometry import all_on
from fieldgrid.sim.tractor import Simulator

from .support import CONFIGFS, ECU, SimChip, edges, j1939_socket, recv_until

WORK, LED, WDOG = 0, 1, 2


@pytest.fixture
def chip() -> Iterator[SimChip]:
    if not CONFIGFS.exists():
        pytest.skip("no gpio-sim in this kernel (the VM runner builds it: see build/vm/)")
    c = SimChip(["WORK", "LED", "WDOG"])
    c.pull(WORK, up=True)  # switch open: raised
    yield c
    c.close()


def gpio_config(sim: SimChip, **over: str) -> str:
    """A daemon config with GPIO on `sim`; `over` replaces gpio.* values (TOML text)."""
    keys = {"enabled": "true", "chip": f'"{sim.label}"', "work_switch_line": '"WORK"',
            "work_switch_active_low": "true", "debounce_ms": "30", "led_line": '"LED"',
            "watchdog_line": '"2"'} | over
    # Generous input timeouts: the emulated guest's Python may stall for a while. No GNSS on
    # this machine: its global map is in odom (which cannot be persisted).
    return ("[storage]\nenabled = false\n[global_map]\nframe = \"odom\"\n"
            "[pose]\nspeed_timeout_ms = 5000\nheading_timeout_ms = 5000\n"
            "[implement]\nprocess_data_timeout_ms = 10000\n[gpio]\n"
            + "".join(f"{k} = {v}\n" for k, v in keys.items()))


def test_gpiod_backend_unit_tests_pass_on_the_sim_chip(build_dir: Path) -> None:
    binary = build_dir / "firmware" / "gpio" / "fg_gpio_gpiod_test"
    if not binary.exists():
        pytest.skip(f"{binary} not built (libgpiod-dev missing at configure time)")
    if not CONFIGFS.exists():
        pytest.skip("no gpio-sim in this kernel")
    result = subprocess.run([str(binary)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout[-3000:]
    assert "[  SKIPPED ]" not in result.stdout, result.stdout[-3000:]
    assert result.stdout.count("[       OK ] GpiodBoardSim.") == 4, result.stdout[-3000:]


def run_daemon_to_exit(start_daemon: Callable[..., Daemon], config: str) -> tuple[int, str]:
    d = start_daemon(config)
    code = d.proc.wait(timeout=30)
    d.stop()
    d.killed = True  # exited by itself; the fixture must not expect 0
    return code, "\n".join(d.lines)


def test_a_missing_chip_or_line_is_a_start_up_error(chip: SimChip,
                                                     start_daemon: Callable[..., Daemon]) -> None:
    code, err = run_daemon_to_exit(start_daemon, gpio_config(chip, chip='"fg-no-such-chip"'))
    assert code == 1
    assert (f'fieldgridd: gpio: gpio.chip = "fg-no-such-chip": no such GPIO chip (found: '
            f"{chip.chip} [{chip.label}] 3 lines") in err
    code, err = run_daemon_to_exit(start_daemon, gpio_config(chip, led_line='"STATUS"'))
    assert code == 1
    assert (f'fieldgridd: gpio: gpio.led_line = "STATUS": no line of that name on {chip.chip} '
            f'[{chip.label}] (lines: 0 "WORK", 1 "LED", 2 "WDOG")') in err


def mapping_is(codec: MessageCodec, active: bool
               ) -> Callable[[bytes, tuple[str, int, int, int]], bool]:
    """Matches an FG_Diagnostics of the daemon whose MappingActive is `active`."""
    def match(data: bytes, addr: tuple[str, int, int, int]) -> bool:
        if addr[2] != j1939.PGN_FG_DIAGNOSTICS or addr[3] != ECU:
            return False
        msg = can.Message(arbitration_id=j1939.pack_id(6, j1939.PGN_FG_DIAGNOSTICS, ECU),
                          data=data, is_extended_id=True)
        decoded = codec.decode(msg)
        assert decoded is not None
        return bool(decoded[1]["MappingActive"]) == active
    return match


def test_work_switch_gates_mapping_and_the_led_and_watchdog_toggle(
        chip: SimChip, start_daemon: Callable[..., Daemon]) -> None:
    codec = MessageCodec()
    d = start_daemon(gpio_config(chip))
    d.wait_for_line(rf'gpio {chip.chip} \[{chip.label}\]: work switch "WORK" \(0\) active-low, '
                    r'LED "LED" \(1\), watchdog "WDOG" \(2\)', timeout=20)
    d.wait_for_line(r"address claimed 0x80", timeout=20)
    stop = threading.Event()
    with can.Bus(interface="socketcan", channel="vcan0") as bus, j1939_socket() as s:
        sim = Simulator(bus, navigation=None, answer_requests=False)
        sim.claim_addresses()  # the daemon learns its sources from claimed nodes only
        sim.set_sections(all_on(8))
        feeder = threading.Thread(target=lambda: sim.stand(3600, until=stop.is_set), daemon=True)
        feeder.start()
        try:
            # Raised: the process data says all sections work, yet nothing maps.
            recv_until(s, mapping_is(codec, False), timeout=30)
            led = chip.samples(LED, 3.0)
            assert edges(led) >= 2, led  # blinking (fault / ready)
            dog = chip.samples(WDOG, 1.0)
            assert set(dog) == {0, 1}, dog  # toggled every cycle
            # Lowered (switch closed to ground): mapping, the LED steady on.
            chip.pull(WORK, up=False)
            recv_until(s, mapping_is(codec, True), timeout=30)
            assert set(chip.samples(LED, 1.5)) == {1}
            # Raised again: mapping stops.
            chip.pull(WORK, up=True)
            recv_until(s, mapping_is(codec, False), timeout=30)
        finally:
            stop.set()
            sim.stop()
            feeder.join(timeout=10)
