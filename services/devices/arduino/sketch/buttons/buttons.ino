// Teaching box buttons, touch pads and lights for an Arduino Uno: the line protocol of docs/DEVICES.md §4.
//
//   115200 8N1, ASCII lines ending in '\n', at most 64 characters, names [a-z_]+.
//   device -> host: HELLO buttons proto=1 fw=<version>   (once after every reset)
//                   BTN <name> down|up                   (debounced, DEBOUNCE_MS)
//                   TOUCH <name> down|up                 (a touch pad, debounced the same way; fw 1.1)
//                   OK <cmd> | ERR <code> <text>         (exactly one per non-blank host line)
//   host -> device: LED <name> on|off|blink <period_ms>  (blinking runs here, on millis())
//                   STATE?   (one BTN line per button, one TOUCH line per pad, one LED line per LED,
//                             then OK STATE?)
//                   PING     (PONG, then OK PING)
//
// Error codes: 1 unknown command, 2 bad argument, 3 unknown led, 4 line too long.
// A blink period is the whole on+off cycle; the LED is on during the first half. A blank host line is
// ignored (no reply). The Python twin of this sketch is services/devices/arduino/emulator.py: change both.
// Wiring: see README.md next to this folder. Edit the pin tables below for other wiring.

#include <Arduino.h>

#define FW_VERSION "1.1.0"

static const unsigned long BAUD = 115200;
static const unsigned long DEBOUNCE_MS = 15;       // docs/DEVICES.md §4: 10-20 ms
static const uint8_t MAX_LINE = 64;                // characters per line, without the newline
static const unsigned int MIN_PERIOD_MS = 10;      // shortest blink period accepted
static const unsigned int MAX_PERIOD_MS = 60000;   // longest blink period accepted

// ---- pin tables: the only place to edit for another wiring --------------------------------------------------
// Buttons: INPUT_PULLUP, the switch connects the pin to GND (pressed = LOW).
// Touch pads: TTP223 modules set to active-low output (jumper A closed, B open: momentary), OUT to the pin,
// INPUT_PULLUP as for a button (touched = LOW; a pad with no module attached reads untouched).
// LEDs: pin -> 220 ohm resistor -> LED anode, cathode to GND (on = HIGH).
// Pins 0 and 1 are the USB serial port; 13 is flashed by the bootloader at reset: leave them free.
// Every table needs at least one entry (C++ has no empty arrays).
struct InputPin { const char *name; uint8_t pin; };
struct LedPin { const char *name; uint8_t pin; };

static const InputPin BUTTON_PINS[] = {
  {"training", 2},
  {"reset", 3},
  {"approve", 4},
  {"disapprove", 5},
  {"happy", 6},
  {"sad", 7},
};
static const InputPin PAD_PINS[] = {
  {"head", A0},
  {"chest", A1},
  {"l_arm", A2},
  {"r_arm", A3},
  {"l_leg", A4},
  {"r_leg", A5},
};
static const LedPin LED_PINS[] = {
  {"training", 9},
  {"approve", 10},
  {"disapprove", 11},
};
// --------------------------------------------------------------------------------------------------------------

static const uint8_t N_BUTTONS = sizeof(BUTTON_PINS) / sizeof(BUTTON_PINS[0]);
static const uint8_t N_PADS = sizeof(PAD_PINS) / sizeof(PAD_PINS[0]);
static const uint8_t N_LEDS = sizeof(LED_PINS) / sizeof(LED_PINS[0]);

enum LedMode : uint8_t { LED_OFF = 0, LED_ON = 1, LED_BLINK = 2 };

struct InputState {
  bool stable;              // debounced state reported to the host (true = pressed)
  bool lastRaw;             // last raw reading
  unsigned long lastChange; // millis() when the raw reading last changed
};

struct LedState {
  LedMode mode;
  unsigned int periodMs;    // blink period (whole cycle), only for LED_BLINK
  unsigned long start;      // millis() when blinking started (phase origin)
  bool lit;                 // what the pin currently shows
};

static InputState buttons[N_BUTTONS];
static InputState pads[N_PADS];
static LedState leds[N_LEDS];

static char lineBuf[MAX_LINE + 1];
static uint8_t lineLen = 0;
static bool lineOverflow = false;

// ---- output helpers: every line ends in a single '\n' (not println's "\r\n") ---------------------------------

static void endLine() { Serial.write('\n'); }

static void sendOk(const char *cmd) {
  Serial.print(F("OK "));
  Serial.print(cmd);
  endLine();
}

static void sendErr(uint8_t code, const __FlashStringHelper *text) {
  Serial.print(F("ERR "));
  Serial.print(code);
  Serial.write(' ');
  Serial.print(text);
  endLine();
}

// "BTN <name> down|up" or "TOUCH <name> down|up"
static void sendInput(const __FlashStringHelper *word, const InputPin &pin, const InputState &state) {
  Serial.print(word);
  Serial.print(pin.name);
  Serial.print(state.stable ? F(" down") : F(" up"));
  endLine();
}

static void sendLed(uint8_t i) {
  Serial.print(F("LED "));
  Serial.print(LED_PINS[i].name);
  if (leds[i].mode == LED_ON) {
    Serial.print(F(" on"));
  } else if (leds[i].mode == LED_OFF) {
    Serial.print(F(" off"));
  } else {
    Serial.print(F(" blink "));
    Serial.print(leds[i].periodMs);
  }
  endLine();
}

// ---- LEDs -----------------------------------------------------------------------------------------------------

static void writeLed(uint8_t i, bool lit) {
  if (lit != leds[i].lit) {
    digitalWrite(LED_PINS[i].pin, lit ? HIGH : LOW);
    leds[i].lit = lit;
  }
}

static void updateLeds(unsigned long now) {
  for (uint8_t i = 0; i < N_LEDS; i++) {
    bool lit;
    if (leds[i].mode == LED_ON) {
      lit = true;
    } else if (leds[i].mode == LED_OFF) {
      lit = false;
    } else {
      // unsigned subtraction is correct across the millis() wrap (every 49.7 days)
      lit = ((now - leds[i].start) % leds[i].periodMs) < (leds[i].periodMs / 2);
    }
    writeLed(i, lit);
  }
}

static void setLed(uint8_t i, LedMode mode, unsigned int periodMs) {
  // re-sending the same blink keeps its phase (a host re-applying its state does not make it stutter)
  bool sameBlink = (mode == LED_BLINK && leds[i].mode == LED_BLINK && leds[i].periodMs == periodMs);
  if (!sameBlink) {
    leds[i].mode = mode;
    leds[i].periodMs = (mode == LED_BLINK) ? periodMs : 0;
    leds[i].start = millis();
  }
  updateLeds(millis());
}

// ---- host lines -----------------------------------------------------------------------------------------------

static bool validName(const char *s) {
  if (*s == '\0') return false;
  for (; *s; s++) {
    if (!((*s >= 'a' && *s <= 'z') || *s == '_')) return false;
  }
  return true;
}

// "10".."60000" only digits, at most 5 of them; false otherwise.
static bool parsePeriod(const char *s, unsigned int *out) {
  uint8_t n = 0;
  unsigned long value = 0;
  for (; *s; s++) {
    if (*s < '0' || *s > '9' || ++n > 5) return false;
    value = value * 10 + (unsigned long)(*s - '0');
  }
  if (n == 0 || value < MIN_PERIOD_MS || value > MAX_PERIOD_MS) return false;
  *out = (unsigned int)value;
  return true;
}

static int8_t findLed(const char *name) {
  for (uint8_t i = 0; i < N_LEDS; i++) {
    if (strcmp(LED_PINS[i].name, name) == 0) return (int8_t)i;
  }
  return -1;
}

static void sendLedUsage() { sendErr(2, F("usage LED <name> on|off|blink <ms>")); }

static void handleLine(char *line) {
  // split on runs of spaces, in place; count every token, keep the first four
  char *tok[4];
  uint8_t n = 0;
  char *p = line;
  while (*p) {
    while (*p == ' ') p++;
    if (*p == '\0') break;
    if (n < 4) tok[n] = p;
    if (n < 255) n++;
    while (*p && *p != ' ') p++;
    if (*p) *p++ = '\0';
  }
  if (n == 0) return;  // blank line: ignored, no reply

  if (strcmp(tok[0], "PING") == 0) {
    if (n != 1) { sendErr(2, F("unexpected argument")); return; }
    Serial.print(F("PONG"));
    endLine();
    sendOk("PING");
    return;
  }
  if (strcmp(tok[0], "STATE?") == 0) {
    if (n != 1) { sendErr(2, F("unexpected argument")); return; }
    for (uint8_t i = 0; i < N_BUTTONS; i++) sendInput(F("BTN "), BUTTON_PINS[i], buttons[i]);
    for (uint8_t i = 0; i < N_PADS; i++) sendInput(F("TOUCH "), PAD_PINS[i], pads[i]);
    for (uint8_t i = 0; i < N_LEDS; i++) sendLed(i);
    sendOk("STATE?");
    return;
  }
  if (strcmp(tok[0], "LED") == 0) {
    if (n < 3 || n > 4 || !validName(tok[1])) { sendLedUsage(); return; }
    int8_t led = findLed(tok[1]);
    if (led < 0) { sendErr(3, F("unknown led")); return; }
    if (strcmp(tok[2], "on") == 0 || strcmp(tok[2], "off") == 0) {
      if (n != 3) { sendLedUsage(); return; }
      setLed((uint8_t)led, tok[2][1] == 'n' ? LED_ON : LED_OFF, 0);
      sendOk("LED");
      return;
    }
    if (strcmp(tok[2], "blink") == 0) {
      if (n != 4) { sendLedUsage(); return; }
      unsigned int period;
      if (!parsePeriod(tok[3], &period)) { sendErr(2, F("bad period")); return; }
      setLed((uint8_t)led, LED_BLINK, period);
      sendOk("LED");
      return;
    }
    sendLedUsage();
    return;
  }
  sendErr(1, F("unknown command"));
}

static void pollSerial() {
  while (Serial.available() > 0) {
    int c = Serial.read();
    if (c < 0) break;
    if (c == '\r') continue;
    if (c == '\n') {
      if (lineOverflow) {
        sendErr(4, F("line too long"));
      } else {
        lineBuf[lineLen] = '\0';  // a NUL inside the line ends it early (the emulator does the same)
        handleLine(lineBuf);
      }
      lineLen = 0;
      lineOverflow = false;
      continue;
    }
    if (lineLen < MAX_LINE) {
      lineBuf[lineLen++] = (char)c;
    } else {
      lineOverflow = true;  // keep reading to the newline, then answer ERR 4 once
    }
  }
}

// ---- buttons and touch pads: the same inputs, debounced alike ------------------------------------------------

static void pollInputs(const __FlashStringHelper *word, const InputPin *pins, InputState *states, uint8_t n,
                       unsigned long now) {
  for (uint8_t i = 0; i < n; i++) {
    bool raw = digitalRead(pins[i].pin) == LOW;
    if (raw != states[i].lastRaw) {
      states[i].lastRaw = raw;
      states[i].lastChange = now;
    } else if (raw != states[i].stable && (now - states[i].lastChange) >= DEBOUNCE_MS) {
      states[i].stable = raw;
      sendInput(word, pins[i], states[i]);
    }
  }
}

// an input held at reset starts as pressed: STATE? reports it, no BTN/TOUCH line is sent for it
static void startInputs(const InputPin *pins, InputState *states, uint8_t n, unsigned long now) {
  for (uint8_t i = 0; i < n; i++) {
    bool raw = digitalRead(pins[i].pin) == LOW;
    states[i].stable = raw;
    states[i].lastRaw = raw;
    states[i].lastChange = now;
  }
}

// ---- main -----------------------------------------------------------------------------------------------------

void setup() {
  for (uint8_t i = 0; i < N_LEDS; i++) {
    pinMode(LED_PINS[i].pin, OUTPUT);
    digitalWrite(LED_PINS[i].pin, LOW);
    leds[i].mode = LED_OFF;
    leds[i].periodMs = 0;
    leds[i].start = 0;
    leds[i].lit = false;
  }
  for (uint8_t i = 0; i < N_BUTTONS; i++) pinMode(BUTTON_PINS[i].pin, INPUT_PULLUP);
  for (uint8_t i = 0; i < N_PADS; i++) pinMode(PAD_PINS[i].pin, INPUT_PULLUP);
  delay(2);  // let the pull-ups settle before the first reading
  unsigned long now = millis();
  startInputs(BUTTON_PINS, buttons, N_BUTTONS, now);
  startInputs(PAD_PINS, pads, N_PADS, now);
  Serial.begin(BAUD);  // 8N1 is the default
  Serial.print(F("HELLO buttons proto=1 fw=" FW_VERSION));
  endLine();
}

void loop() {
  pollSerial();
  unsigned long now = millis();
  pollInputs(F("BTN "), BUTTON_PINS, buttons, N_BUTTONS, now);
  pollInputs(F("TOUCH "), PAD_PINS, pads, N_PADS, now);
  updateLeds(now);
}
