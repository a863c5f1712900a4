/*
 * The portable core: docs/protocol.md's MCU side (framing, messages, handshake, CONFIG, ENABLE/DISABLE,
 * SETPOINT, STATE, NAK, the latched host watchdog, faults), the angle -> pulse width mapping and the ADC
 * averaging. No dynamic memory, no registers; it talks to the hardware only through board.h.
 *
 * A board's main loop:
 *
 *     static hx_core core;
 *     hx_core_init(&core, &(hx_board_info){ .adc_bits = 12 });
 *     for (;;) {
 *         hx_core_rx(&core, bytes, n);            // whatever the UART received since the last pass
 *         hx_core_adc_sample(&core, counts);      // each completed scan of the six ADC channels, if any
 *         hx_core_poll(&core);                    // runs the tick when it is due; kicks the watchdog
 *         sleep until the next interrupt (WFI);
 *     }
 *
 * The core schedules its ticks itself on board_time_us(): hx_core_poll runs hx_core_tick once every
 * hx_core_period_us() microseconds, drift-free (each deadline is the previous one plus the period), so the
 * STATE rate is exactly the clock's. A board with a hardware tick timer may instead call hx_core_tick from
 * its main loop when its timer says so, and never hx_core_poll (then it kicks its watchdog itself); it reads
 * the period from hx_core_period_us() after each hx_core_rx (0: not configured, no ticks).
 *
 * All hx_core_* calls must come from one context (the main loop): an ISR hands its bytes and samples over
 * through a buffer the main loop drains.
 */
#ifndef HEXAPOD_CORE_H
#define HEXAPOD_CORE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hexapod/board.h"
#include "hexapod/protocol.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The firmware's own version, reported in HELLO_REPLY. */
#define HX_FW_MAJOR 0
#define HX_FW_MINOR 1
#define HX_FW_PATCH 0

/* Hard stops of the reference robot, 0.01 degree: a SETPOINT beyond them is NAKed OUT_OF_RANGE. */
#define HX_ANGLE_LIMIT_CDEG 9500

/* Servo defaults where hx_board_info leaves a field 0: 50 Hz frames, 1500 us at 0 degrees, 10.00 us per degree. */
#define HX_PWM_HZ_DEFAULT 50
#define HX_SERVO_CENTER_US_DEFAULT 1500
#define HX_SERVO_GAIN_DEFAULT 1000 /* 0.01 us per degree */

/*
 * What the board tells the core about itself, and the robot's servo mapping: pulse = center + gain * angle,
 * per channel (trim and gain; gain's sign is the servo's direction). The mapping is the robot's data, kept
 * with the board (the wire protocol has no message for it yet); a field left 0 takes the default above.
 */
typedef struct {
    uint8_t adc_bits;                 /* ADC resolution, reported in HELLO_REPLY (the STM32F103: 12) */
    uint16_t pwm_hz;                  /* servo frame rate, 50 (analog) .. 333 (digital servos) */
    uint16_t center_us[HX_CHANNELS];  /* pulse at 0 degrees, us (trim) */
    int16_t gain[HX_CHANNELS];        /* 0.01 us per degree */
} hx_board_info;

/* Counters since hx_core_init (what the Python decoder calls stats, plus what the MCU did). */
typedef struct {
    uint32_t frames_ok;        /* intact frames handled (including refused ones) */
    uint32_t idle;             /* empty frames (a lone 0x00) */
    uint32_t oversize;         /* more than HX_MAX_ENCODED_FRAME bytes without a delimiter */
    uint32_t framing_errors;   /* COBS invalid or fewer than 5 decoded bytes */
    uint32_t crc_errors;       /* CRC mismatch */
    uint32_t naks;             /* NAKs sent */
    uint32_t states;           /* STATEs sent */
    uint32_t setpoints;        /* SETPOINTs accepted */
    uint32_t watchdog_trips;   /* host watchdog trips */
    uint32_t adc_stale_ticks;  /* ticks with no ADC sample since the previous tick */
} hx_counters;

/* The session states of docs/protocol.md section 4. */
typedef enum { HX_UNSYNCED = 0, HX_SYNCED = 1, HX_RUNNING = 2 } hx_session;

/*
 * The core's whole state. A board allocates one statically; its fields are the core's, read them through
 * the accessors below. ~250 bytes of RAM.
 */
typedef struct {
    hx_board_info board;
    /* receiver: the COBS bytes of the frame being received */
    uint8_t rx[HX_MAX_ENCODED_FRAME];
    uint8_t rx_len;
    bool rx_discarding; /* oversize: skipping to the next 0x00 */
    /* session */
    hx_session session;
    uint16_t tx_seq;
    uint16_t rate_hz;
    uint16_t watchdog_ms;
    uint32_t period_us;
    uint32_t next_tick_us;
    /* drives */
    bool enabled;
    bool pulsing;           /* a SETPOINT has been applied since ENABLE */
    uint8_t fault;          /* hx_fault */
    bool watchdog_tripped;
    uint32_t last_feed_us;  /* later of ENABLE, CONFIG and the last valid SETPOINT */
    bool pending;           /* a SETPOINT waits for the next tick */
    int16_t pending_cdeg[HX_CHANNELS];
    uint16_t pending_seq;
    int16_t target_cdeg[HX_CHANNELS];
    uint16_t last_setpoint_seq;
    /* servo mapping */
    uint16_t pwm_hz;
    uint16_t center_us[HX_CHANNELS];
    int16_t gain[HX_CHANNELS]; /* 0.01 us per degree, sign = direction */
    /* ADC averaging */
    uint32_t adc_sum[HX_CHANNELS];
    uint16_t adc_n;
    uint16_t adc_last[HX_CHANNELS];
    hx_counters counters;
} hx_core;

/* Power-on: UNSYNCED, no configuration, no fault, drives off; the servo mapping of board (defaults for fields
 * left 0, out-of-range values too). Calls board_pwm_rate. */
void hx_core_init(hx_core *c, const hx_board_info *board);

/* Feed bytes received from the host, any amount, cut anywhere. Replies (HELLO_REPLY, NAK) are written
 * with board_uart_write before it returns. */
void hx_core_rx(hx_core *c, const uint8_t *data, size_t n);

/* Deliver one completed conversion of the six ADC channels, raw counts. Each tick averages what arrived since
 * the previous tick (rounded); a tick with none repeats the last values and sets STATE's adc_stale bit. */
void hx_core_adc_sample(hx_core *c, const uint16_t counts[HX_CHANNELS]);

/* Run the tick if it is due on board_time_us(), and kick the hardware watchdog. Returns true if it ticked. */
bool hx_core_poll(hx_core *c);

/* One tick now: sample the averaged ADC and the clock, check the host watchdog, apply the newest SETPOINT,
 * drive the PWM, send STATE. Does nothing unless RUNNING. */
void hx_core_tick(hx_core *c);

/* The tick period, us (round(1e6 / rate_hz)); 0 before CONFIG (no ticks). */
uint32_t hx_core_period_us(const hx_core *c);

/* The PWM frame rate the core wants, Hz (also passed to board_pwm_rate when it changes). */
uint16_t hx_core_pwm_hz(const hx_core *c);

/* Latch a fault the board detected (HX_FAULT_DRIVE_STALL, HX_FAULT_OVERCURRENT, HX_FAULT_INTERNAL): drives
 * off, fault reported in every STATE until CLEAR_FAULT. HX_FAULT_NONE is ignored. */
void hx_core_fault(hx_core *c, uint8_t fault);

/* Accessors (for boards and tests). */
hx_session hx_core_session(const hx_core *c);
bool hx_core_enabled(const hx_core *c);
uint8_t hx_core_fault_code(const hx_core *c);
const hx_counters *hx_core_counters(const hx_core *c);

/* The pulse width for angle_cdeg (0.01 degree) through a center (us) and gain (0.01 us/degree), ns, clamped to
 * 500-2500 us. Pure; exposed for tests and calibration. */
uint32_t hx_pulse_ns(int16_t angle_cdeg, uint16_t center_us, int16_t gain);

#ifdef __cplusplus
}
#endif

#endif /* HEXAPOD_CORE_H */
