/*
 * The board interface: what the portable core needs from the hardware, and nothing more.
 *
 * Each board (boards/host, boards/stm32f103, boards/qemu) implements every function declared here. The core
 * calls them only from inside hx_core_*() calls, which a board makes from one context (its main loop), never
 * from an interrupt, so none of these needs to be reentrant. The core knows no registers: pins, timers, DMA
 * channels and clock trees are the board's business.
 */
#ifndef HEXAPOD_BOARD_H
#define HEXAPOD_BOARD_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Six drives: six PWM outputs and six ADC channels, drive order 0..5 as on the wire. */
#define HX_CHANNELS 6

/*
 * Output one pulse width per servo, in nanoseconds (500000..2500000: 500-2500 us), or 0 for "no pulses" on
 * that channel (an analog servo then goes limp). Nanoseconds rather than microseconds because at ~10 us per
 * degree a whole microsecond is 0.1 degree, coarser than the wire's 0.01 degree; a timer converts with
 * counts = pulse_ns * timer_hz / 1e9 and keeps what resolution it has. Called at most once per tick; the
 * board latches the new widths at its next PWM period (no glitch mid-pulse).
 */
void board_pwm_set(const uint32_t pulse_ns[HX_CHANNELS]);

/*
 * Set the PWM frame rate, Hz (50 for analog servos, up to 333 for digital ones). Called once, by hx_core_init,
 * with the rate of the board's servo mapping (hx_board_info.pwm_hz), before any pulse.
 */
void board_pwm_rate(uint16_t hz);

/*
 * Switch the servos' power stage (a MOSFET or relay on the servo supply), if the board has one; a board
 * without one does nothing. The core switches it off before it stops the pulses, and on before it starts them.
 */
void board_drive_power(bool on);

/*
 * Queue n bytes for the host. The board must take all of them: buffer them (interrupt or DMA transmit) or, if
 * its buffer is full, wait until there is room. The core writes whole frames, at most HX_MAX_WIRE_FRAME bytes
 * per call (see core.h), and per tick at most one STATE and a few replies.
 */
void board_uart_write(const uint8_t *data, size_t n);

/*
 * The microsecond clock: free-running, 32 bits, wraps every 2^32 us (~71.6 min). STATE.mcu_time_us is this
 * clock at the sampling instant, and the host watchdog and the tick schedule are measured on it; the core only
 * ever takes differences (unsigned, wrap-safe). It must be monotonic between wraps.
 */
uint32_t board_time_us(void);

/*
 * Kick the hardware watchdog (the STM32's IWDG) against a firmware hang. The core kicks it from hx_core_poll,
 * so a board whose main loop stops calling the core resets. A board without one does nothing.
 */
void board_watchdog_kick(void);

#ifdef __cplusplus
}
#endif

#endif /* HEXAPOD_BOARD_H */
