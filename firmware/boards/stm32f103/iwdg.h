/* The independent watchdog against a firmware hang: a main loop that stops calling the core stops kicking it,
 * and the MCU resets into its safe state (timers reset, no pulses, drives limp). */
#ifndef STM32F1_IWDG_DRIVER_H
#define STM32F1_IWDG_DRIVER_H

#include <stdint.h>

/*
 * Start the watchdog; from here on it cannot be stopped.
 *
 * Args:
 *     timeout_ms: nominal timeout, 1-409 ms at the 40 kHz LSI's nominal rate (the LSI varies from 30 to
 *                 60 kHz between parts, so the real timeout is 0.67 to 1.33 times this)
 */
void iwdg_start(uint32_t timeout_ms);

/* Reload the counter. */
void iwdg_kick(void);

#endif
