"""The sketch and its Python twin answer alike: buttons.ino is compiled for the host (g++, a stub Arduino.h
with a virtual millis() and scripted pins), fed the same host lines, button and touch pad bounces as the
emulator, and the two byte streams must be identical. Skipped without a C++ compiler."""
from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import pytest
import serial

from services.devices.arduino.emulator import ArduinoEmulator, EmulatorConfig, wait_for

pytestmark = pytest.mark.slow  # spawns processes

SKETCH = Path(__file__).resolve().parents[3] / "services/devices/arduino/sketch/buttons/buttons.ino"
CXX = shutil.which("g++") or shutil.which("clang++")

ARDUINO_H = r"""
#pragma once
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <stdlib.h>
class __FlashStringHelper;
#define F(s) (reinterpret_cast<const __FlashStringHelper *>(s))
#define HIGH 1
#define LOW 0
#define INPUT 0
#define OUTPUT 1
#define INPUT_PULLUP 2
#define A0 14
#define A1 15
#define A2 16
#define A3 17
#define A4 18
#define A5 19
extern unsigned long g_ms;
extern int g_pins[32];
extern unsigned char g_rx[65536];
extern unsigned g_rx_head, g_rx_tail;
inline unsigned long millis() { return g_ms; }
inline void delay(unsigned long ms) { g_ms += ms; }
inline void pinMode(uint8_t, uint8_t) {}
inline void digitalWrite(uint8_t, uint8_t) {}
inline int digitalRead(uint8_t pin) { return g_pins[pin] ? LOW : HIGH; }  // g_pins: 1 = pressed
struct SerialStub {
  void begin(unsigned long) {}
  int available() { return (int)(g_rx_tail - g_rx_head); }
  int read() { return g_rx_head < g_rx_tail ? g_rx[g_rx_head++] : -1; }
  void write(uint8_t c) { fputc(c, stdout); }
  void print(const char *s) { fputs(s, stdout); }
  void print(const __FlashStringHelper *s) { fputs(reinterpret_cast<const char *>(s), stdout); }
  void print(unsigned char v) { printf("%u", (unsigned)v); }
  void print(unsigned int v) { printf("%u", v); }
  void print(int v) { printf("%d", v); }
  void print(unsigned long v) { printf("%lu", v); }
};
extern SerialStub Serial;
"""

HARNESS = r"""
#include "Arduino.h"
unsigned long g_ms = 0;
int g_pins[32];
unsigned char g_rx[65536];
unsigned g_rx_head = 0, g_rx_tail = 0;
SerialStub Serial;
#include "buttons.ino"
// stdin script, one event per line: "<ms> X <hex bytes>" (host bytes arrive) | "<ms> P <pin> <0|1>" | "<ms> E"
int main() {
  setup();
  char kind; unsigned long at;
  while (scanf("%lu %c", &at, &kind) == 2) {
    while (g_ms < at) { loop(); g_ms++; }
    if (kind == 'E') break;
    if (kind == 'P') { int pin, v; scanf("%d %d", &pin, &v); g_pins[pin] = v; }
    if (kind == 'X') { char hex[300]; scanf("%299s", hex);
      for (char *p = hex; p[0] && p[1]; p += 2) { unsigned b; sscanf(p, "%2x", &b); g_rx[g_rx_tail++] = (unsigned char)b; } }
  }
  return 0;
}
"""

HOST_LINES = [
    b"PING", b"STATE?", b"LED training blink 500", b"LED approve on", b"STATE?", b"LED approve off",
    b"LED training blink 500", b"", b"   ", b"PING x", b"ping", b"STATE? x", b"LED", b"LED training",
    b"LED Training on", b"LED happy on", b"LED training blink 5", b"LED training blink 60001",
    b"LED training blink 0600", b"LED training blink 012345", b"LED training dim", b"LED training on 5",
    b"LED training blink 500 1", b"LED a b c d e f", b"x" * 64, b"x" * 65, b"LED  training   on  ", b"PING\r",
    b"PI\x00NG", b"STATE?\x00junk", b"\xff\xfe", b"LED disapprove blink 10", b"STATE?",
]
APPROVE_PIN = 4  # the sketch's pin table
CHEST_PIN = 15  # A1, the sketch's PAD_PINS


def sketch_transcript(tmp: Path) -> bytes:
    (tmp / "Arduino.h").write_text(ARDUINO_H)
    (tmp / "harness.cpp").write_text(HARNESS)
    shutil.copy(SKETCH, tmp / "buttons.ino")
    exe = tmp / "sketch"
    build = subprocess.run([CXX, "-std=gnu++11", "-Wall", "-Wextra", "-Werror", "-Wno-unused-result",
                            "-I", str(tmp), "-o", str(exe), str(tmp / "harness.cpp")],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    nl, ping, state = b"\n", b"PING\n".hex(), b"STATE?\n".hex()
    script, t = [], 10
    for line in HOST_LINES:  # each host line followed by a PING as a separator, 10 ms apart
        script.append(f"{t} X {(line + nl).hex()}")
        script.append(f"{t + 5} X {ping}")
        t += 10
    t += 100
    bounce = [1, 0, 1, 0, 1]  # press with 2 bounces, 1 ms apart
    for i, v in enumerate(bounce):
        script.append(f"{t + i} P {APPROVE_PIN} {v}")
    t += 100
    for i, v in enumerate([0, 1, 0, 1, 0]):  # release with 2 bounces
        script.append(f"{t + i} P {APPROVE_PIN} {v}")
    t += 100
    script += [f"{t} P {APPROVE_PIN} 1", f"{t + 4} P {APPROVE_PIN} 0"]  # a 4 ms glitch
    t += 100
    for i, v in enumerate([1, 0, 1]):  # a pad touched with 1 bounce, held over the STATE? below
        script.append(f"{t + i} P {CHEST_PIN} {v}")
    t += 100
    script.append(f"{t} X {state}")
    t += 100
    for i, v in enumerate([0, 1, 0]):  # let go with 1 bounce
        script.append(f"{t + i} P {CHEST_PIN} {v}")
    t += 100
    script += [f"{t} P {CHEST_PIN} 1", f"{t + 4} P {CHEST_PIN} 0"]  # a 4 ms glitch of the pad
    t += 100
    script += [f"{t} X {state}", f"{t + 50} E"]
    run = subprocess.run([str(exe)], input="\n".join(script).encode(), capture_output=True, timeout=10)
    assert run.returncode == 0
    return run.stdout


def read_until(ser: serial.Serial, marker: bytes, timeout: float = 1.0) -> bytes:
    deadline = time.monotonic() + timeout
    buf = b""
    while not buf.endswith(marker):
        assert time.monotonic() < deadline, f"no {marker!r}, got {buf!r}"
        buf += ser.read(1)
    return buf


def emulator_transcript() -> bytes:
    config = EmulatorConfig(fw="1.1.0", boot_s=0.02)
    with ArduinoEmulator(config) as emu, serial.Serial(emu.port, 115200, timeout=0.05) as ser:
        out = read_until(ser, b"\n")
        pings = 0
        for line in HOST_LINES:
            ser.write(line + b"\n" + b"PING\n")
            pings += 1 + (line.replace(b"\r", b"").strip() == b"PING")  # a PING line answers OK PING too
            while out.count(b"OK PING\n") < pings:
                out += read_until(ser, b"OK PING\n")
        emu.press("approve", bounce=2)
        assert wait_for(lambda: emu.settled, 1.0)
        emu.release("approve", bounce=2)
        assert wait_for(lambda: emu.settled, 1.0)
        emu.glitch("approve", width_s=0.004)
        assert wait_for(lambda: emu.settled, 1.0)
        emu.press("chest", bounce=1, pad=True)
        assert wait_for(lambda: emu.settled, 1.0)
        ser.write(b"STATE?\n")
        out += read_until(ser, b"OK STATE?\n")
        emu.release("chest", bounce=1, pad=True)
        assert wait_for(lambda: emu.settled, 1.0)
        emu.glitch("chest", width_s=0.004, pad=True)
        assert wait_for(lambda: emu.settled, 1.0)
        ser.write(b"STATE?\n")
        out += read_until(ser, b"OK STATE?\n")
        return out


@pytest.mark.skipif(CXX is None, reason="no C++ compiler to build the sketch for the host")
def test_sketch_and_emulator_say_the_same_bytes(tmp_path: Path) -> None:
    sketch = sketch_transcript(tmp_path)
    twin = emulator_transcript()
    # the bounces made one down and one up, the glitch nothing, then the pad's down and a STATE? listing
    # with the pad held, its up, and the final listing (the pad's glitch made nothing)
    tail = sketch.split(b"OK PING\n")[-1].split(b"OK STATE?\n")
    assert tail[0].startswith(b"BTN approve down\nBTN approve up\nTOUCH chest down\nBTN training up\n")
    assert b"TOUCH head up\nTOUCH chest down\n" in tail[0] and b"TOUCH r_leg up\nLED training on\n" in tail[0]
    assert tail[1].startswith(b"TOUCH chest up\nBTN training up\n") and b"TOUCH chest up\nTOUCH l_arm" in tail[1]
    assert sketch.split(b"\n") == twin.split(b"\n")
