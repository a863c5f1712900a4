/* Angle -> servo pulse width: the only place the core knows what a servo wants. */
#include "hexapod/core.h"

#define PULSE_MIN_NS 500000L
#define PULSE_MAX_NS 2500000L

uint32_t hx_pulse_ns(int16_t angle_cdeg, uint16_t center_us, int16_t gain) {
    /* angle in 0.01 degree times gain in 0.01 us/degree is 1e-4 us = 0.1 ns: divide by 10, rounding half away
     * from zero so that +a and -a land symmetrically around the center. |product| <= 32767 * 32767 fits. */
    int32_t product = (int32_t)angle_cdeg * (int32_t)gain;
    int32_t offset_ns = (product >= 0) ? (product + 5) / 10 : (product - 5) / 10;
    int32_t ns = (int32_t)center_us * 1000 + offset_ns;
    if (ns < PULSE_MIN_NS) {
        ns = PULSE_MIN_NS;
    } else if (ns > PULSE_MAX_NS) {
        ns = PULSE_MAX_NS;
    }
    return (uint32_t)ns;
}
