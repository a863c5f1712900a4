/*
 * The MCU's side of docs/protocol.md section 4: receiver, handshake, commands, NAKs, the tick and the host
 * watchdog. Everything the core does happens inside hx_core_rx / hx_core_poll / hx_core_tick; the hardware is
 * reached only through board.h.
 */
#include <string.h>

#include "hexapod/core.h"

#define RATE_MIN_HZ 1u
#define RATE_MAX_HZ 1000u
#define WATCHDOG_MIN_MS 10u
#define WATCHDOG_MAX_MS 10000u
/* watchdog_ms * rate_hz >= 2000: the watchdog spans at least two ticks, or one late SETPOINT trips it. */
#define WATCHDOG_MIN_PERIODS_X1000 2000u
#define PWM_MIN_HZ 50u
#define PWM_MAX_HZ 333u
#define CENTER_MIN_US 500u
#define CENTER_MAX_US 2500u
#define GAIN_MAX 2000 /* 20 us per degree */

/* --- sending ------------------------------------------------------------------------------------------- */

static void send(hx_core *c, uint8_t code, const uint8_t *payload, size_t n) {
    uint8_t wire[HX_MAX_WIRE_FRAME];
    size_t len = hx_frame_encode((uint8_t)((HX_PROTOCOL_MAJOR << 4) | code), c->tx_seq, payload, n, wire);
    c->tx_seq++;
    board_uart_write(wire, len);
}

static void send_nak(hx_core *c, uint8_t refused_type, uint16_t refused_seq, uint8_t reason) {
    uint8_t p[HX_NAK_SIZE];
    p[0] = refused_type;
    hx_put_u16(&p[1], refused_seq);
    p[3] = reason;
    c->counters.naks++;
    send(c, HX_NAK, p, sizeof p);
}

static void send_hello_reply(hx_core *c) {
    const uint8_t p[HX_HELLO_REPLY_SIZE] = {
        HX_PROTOCOL_MAJOR, HX_PROTOCOL_MINOR, HX_FW_MAJOR, HX_FW_MINOR, HX_FW_PATCH, c->board.adc_bits,
        HX_CHANNELS,
    };
    send(c, HX_HELLO_REPLY, p, sizeof p);
}

/* --- drives ------------------------------------------------------------------------------------------- */

static void drives_off(hx_core *c) {
    static const uint32_t none[HX_CHANNELS] = {0};
    bool was_on = c->enabled;
    c->enabled = false;
    c->pulsing = false;
    c->pending = false;
    /* Power first, then the pulses: a servo never sees a pulse train stop while it still has power to jerk. */
    board_drive_power(false);
    if (was_on) {
        board_pwm_set(none);
    }
}

static void drives_pulse(hx_core *c) {
    uint32_t ns[HX_CHANNELS];
    for (int i = 0; i < HX_CHANNELS; i++) {
        ns[i] = hx_pulse_ns(c->target_cdeg[i], c->center_us[i], c->gain[i]);
    }
    board_pwm_set(ns);
}

static void latch(hx_core *c, uint8_t fault) {
    drives_off(c);
    c->fault = fault;
}

/* The board's servo mapping, with the defaults for what it leaves 0 or sets out of range. */
static void servo_mapping(hx_core *c) {
    const hx_board_info *b = &c->board;
    c->pwm_hz = (b->pwm_hz >= PWM_MIN_HZ && b->pwm_hz <= PWM_MAX_HZ) ? b->pwm_hz : HX_PWM_HZ_DEFAULT;
    for (int i = 0; i < HX_CHANNELS; i++) {
        bool center_ok = b->center_us[i] >= CENTER_MIN_US && b->center_us[i] <= CENTER_MAX_US;
        bool gain_ok = b->gain[i] != 0 && b->gain[i] <= GAIN_MAX && b->gain[i] >= -GAIN_MAX;
        c->center_us[i] = center_ok ? b->center_us[i] : HX_SERVO_CENTER_US_DEFAULT;
        c->gain[i] = gain_ok ? b->gain[i] : HX_SERVO_GAIN_DEFAULT;
    }
    board_pwm_rate(c->pwm_hz);
}

/* What HELLO does: drives off, configuration and pending SETPOINT forgotten, STATE stops; the fault stays. */
static void drop_session(hx_core *c) {
    drives_off(c);
    c->session = HX_UNSYNCED;
    c->rate_hz = 0;
    c->watchdog_ms = 0;
    c->period_us = 0;
    c->last_setpoint_seq = 0;
}

/* --- commands ----------------------------------------------------------------------------------------- */

static void on_hello(hx_core *c, const hx_frame *f) {
    uint8_t major = f->payload[0];
    drop_session(c);
    /* Another major gets our versions too (the layout is frozen), so its host can say which side to update. */
    c->session = (major == HX_PROTOCOL_MAJOR) ? HX_SYNCED : HX_UNSYNCED;
    send_hello_reply(c);
}

static void on_config(hx_core *c, const hx_frame *f) {
    uint16_t rate = hx_get_u16(&f->payload[0]), wd = hx_get_u16(&f->payload[2]);
    if (rate < RATE_MIN_HZ || rate > RATE_MAX_HZ || wd < WATCHDOG_MIN_MS || wd > WATCHDOG_MAX_MS
        || (uint32_t)wd * rate < WATCHDOG_MIN_PERIODS_X1000) {
        send_nak(c, f->type, f->seq, HX_NAK_OUT_OF_RANGE);
        return;
    }
    uint32_t now = board_time_us();
    c->rate_hz = rate;
    c->watchdog_ms = wd;
    c->period_us = (1000000u + rate / 2u) / rate;
    c->session = HX_RUNNING;
    /* From the next tick: the schedule restarts one period from now, and so does the watchdog's count. */
    c->next_tick_us = now + c->period_us;
    c->last_feed_us = now;
}

static void on_enable(hx_core *c, const hx_frame *f) {
    if (c->session != HX_RUNNING) {
        send_nak(c, f->type, f->seq, HX_NAK_NOT_CONFIGURED);
    } else if (c->fault != HX_FAULT_NONE) {
        send_nak(c, f->type, f->seq, HX_NAK_FAULT_LATCHED);
    } else if (!c->enabled) {
        /* Powered, but no pulses until the first SETPOINT: the core cannot turn raw counts into angles (the
         * calibration lives on the host), and an unpulsed servo stays where it is. */
        c->enabled = true;
        c->pulsing = false;
        c->last_feed_us = board_time_us();
        board_drive_power(true);
    }
}

static void on_setpoint(hx_core *c, const hx_frame *f) {
    if (c->session != HX_RUNNING) {
        send_nak(c, f->type, f->seq, HX_NAK_NOT_CONFIGURED);
        return;
    }
    if (!c->enabled) {
        send_nak(c, f->type, f->seq, HX_NAK_NOT_ENABLED);
        return;
    }
    int16_t a[HX_CHANNELS];
    for (int i = 0; i < HX_CHANNELS; i++) {
        a[i] = (int16_t)hx_get_u16(&f->payload[2 * i]);
        if (a[i] > HX_ANGLE_LIMIT_CDEG || a[i] < -HX_ANGLE_LIMIT_CDEG) {
            send_nak(c, f->type, f->seq, HX_NAK_OUT_OF_RANGE); /* the whole SETPOINT: no clamping */
            return;
        }
    }
    memcpy(c->pending_cdeg, a, sizeof a);
    c->pending_seq = f->seq;
    c->pending = true;
    c->last_feed_us = board_time_us();
    c->counters.setpoints++;
}

/* One intact frame (CRC good): NAK precedence is frame-level reasons, then HELLO_REQUIRED, then the command's. */
static void dispatch(hx_core *c, const hx_frame *f) {
    uint8_t major = f->type >> 4, code = f->type & 0x0F;
    bool handshake = code == HX_HELLO || code == HX_HELLO_REPLY; /* decoded whatever the major */
    int size = hx_payload_size(code);
    c->counters.frames_ok++;
    if (major != HX_PROTOCOL_MAJOR && !handshake) {
        send_nak(c, f->type, f->seq, HX_NAK_VERSION_MISMATCH);
        return;
    }
    if (size < 0) {
        send_nak(c, f->type, f->seq, HX_NAK_UNKNOWN_TYPE);
        return;
    }
    if (f->payload_len != (uint8_t)size) {
        send_nak(c, f->type, f->seq, HX_NAK_BAD_PAYLOAD);
        return;
    }
    if (code & 0x8) { /* an MCU -> host message sent to the MCU */
        send_nak(c, f->type, f->seq, HX_NAK_UNKNOWN_TYPE);
        return;
    }
    if (code == HX_HELLO) {
        on_hello(c, f);
        return;
    }
    if (c->session == HX_UNSYNCED) {
        send_nak(c, f->type, f->seq, HX_NAK_HELLO_REQUIRED);
        return;
    }
    switch (code) {
    case HX_CONFIG: on_config(c, f); break;
    case HX_ENABLE: on_enable(c, f); break;
    case HX_DISABLE: drives_off(c); break;
    case HX_SETPOINT: on_setpoint(c, f); break;
    case HX_CLEAR_FAULT:
        c->fault = HX_FAULT_NONE;
        c->watchdog_tripped = false;
        break;
    default: send_nak(c, f->type, f->seq, HX_NAK_UNKNOWN_TYPE); break; /* unreachable: every host code is above */
    }
}

/* --- receiving ---------------------------------------------------------------------------------------- */

static void end_of_frame(hx_core *c) {
    if (c->rx_discarding) { /* the tail of an oversize run, already counted */
        c->rx_discarding = false;
        c->rx_len = 0;
        return;
    }
    if (c->rx_len == 0) {
        c->counters.idle++;
        return;
    }
    hx_frame f;
    hx_decode_result r = hx_frame_decode(c->rx, c->rx_len, &f);
    c->rx_len = 0;
    if (r == HX_DECODE_FRAMING) {
        c->counters.framing_errors++;
    } else if (r == HX_DECODE_CRC) {
        c->counters.crc_errors++; /* never answered: the header cannot be trusted */
    } else {
        dispatch(c, &f);
    }
}

void hx_core_rx(hx_core *c, const uint8_t *data, size_t n) {
    for (size_t i = 0; i < n; i++) {
        uint8_t b = data[i];
        if (b == 0x00) {
            end_of_frame(c);
        } else if (c->rx_discarding) {
            continue;
        } else if (c->rx_len == HX_MAX_ENCODED_FRAME) {
            c->counters.oversize++;
            c->rx_discarding = true;
            c->rx_len = 0;
        } else {
            c->rx[c->rx_len++] = b;
        }
    }
}

/* --- the tick ----------------------------------------------------------------------------------------- */

void hx_core_adc_sample(hx_core *c, const uint16_t counts[HX_CHANNELS]) {
    if (c->adc_n == UINT16_MAX) {
        return; /* no tick for a long while: the average is good enough without more */
    }
    for (int i = 0; i < HX_CHANNELS; i++) {
        c->adc_sum[i] += counts[i];
    }
    c->adc_n++;
}

static bool adc_average(hx_core *c) {
    if (c->adc_n == 0) {
        c->counters.adc_stale_ticks++;
        return false;
    }
    for (int i = 0; i < HX_CHANNELS; i++) {
        c->adc_last[i] = (uint16_t)((c->adc_sum[i] + c->adc_n / 2u) / c->adc_n);
        c->adc_sum[i] = 0;
    }
    c->adc_n = 0;
    return true;
}

void hx_core_tick(hx_core *c) {
    if (c->session != HX_RUNNING) {
        return;
    }
    uint32_t now = board_time_us();
    if (c->enabled && now - c->last_feed_us >= (uint32_t)c->watchdog_ms * 1000u) {
        latch(c, HX_FAULT_WATCHDOG);
        c->watchdog_tripped = true;
        c->counters.watchdog_trips++;
    }
    bool fresh = adc_average(c);
    if (c->pending) {
        memcpy(c->target_cdeg, c->pending_cdeg, sizeof c->target_cdeg);
        c->last_setpoint_seq = c->pending_seq;
        c->pending = false;
        c->pulsing = true;
        drives_pulse(c);
    }
    uint8_t p[HX_STATE_SIZE];
    hx_put_u32(&p[0], now);
    hx_put_u16(&p[4], c->last_setpoint_seq);
    for (int i = 0; i < HX_CHANNELS; i++) {
        hx_put_u16(&p[6 + 2 * i], c->adc_last[i]);
    }
    p[18] = (uint8_t)((c->enabled ? HX_STATUS_ENABLED : 0u) | (c->watchdog_tripped ? HX_STATUS_WATCHDOG : 0u)
                      | (fresh ? 0u : HX_STATUS_ADC_STALE));
    p[19] = c->fault;
    c->counters.states++;
    send(c, HX_STATE, p, sizeof p);
}

bool hx_core_poll(hx_core *c) {
    board_watchdog_kick();
    if (c->session != HX_RUNNING) {
        return false;
    }
    uint32_t now = board_time_us();
    uint32_t late = now - c->next_tick_us;
    if (late >= 0x80000000u) {
        return false; /* not due yet */
    }
    if (late >= c->period_us) {
        /* The board itself was not running for a period or more (a real MCU's timer is never this late): skip
         * the ticks it missed rather than send a burst, and do not count that time against the host, whose
         * SETPOINTs were waiting unread in the board's receive buffer. At most the silence there was: a
         * SETPOINT read just before this poll fed the watchdog after the lateness began, and moving the feed
         * time past `now` would make the next check's `now - last_feed_us` wrap and trip it. */
        if (c->enabled) {
            uint32_t silent = now - c->last_feed_us;
            c->last_feed_us += late < silent ? late : silent;
        }
        c->next_tick_us = now;
    }
    c->next_tick_us += c->period_us;
    hx_core_tick(c);
    return true;
}

/* --- life cycle and accessors ------------------------------------------------------------------------- */

void hx_core_init(hx_core *c, const hx_board_info *board) {
    memset(c, 0, sizeof *c);
    c->board = *board;
    board_drive_power(false);
    servo_mapping(c);
}

void hx_core_fault(hx_core *c, uint8_t fault) {
    if (fault != HX_FAULT_NONE) {
        latch(c, fault);
    }
}

uint32_t hx_core_period_us(const hx_core *c) { return c->session == HX_RUNNING ? c->period_us : 0; }
uint16_t hx_core_pwm_hz(const hx_core *c) { return c->pwm_hz; }
hx_session hx_core_session(const hx_core *c) { return c->session; }
bool hx_core_enabled(const hx_core *c) { return c->enabled; }
uint8_t hx_core_fault_code(const hx_core *c) { return c->fault; }
const hx_counters *hx_core_counters(const hx_core *c) { return &c->counters; }
