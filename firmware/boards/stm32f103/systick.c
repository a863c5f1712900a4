/* SysTick as the microsecond clock (see systick.h). */
#include "systick.h"

#include "startup.h"
#include "stm32f1/cortex_m3.h"

static volatile uint32_t periods;   /* SysTick wraps since systick_init */
static uint32_t period_us;
static uint32_t cycles_per_us;
static uint32_t reload;

void systick_init(uint32_t cpu_hz, uint32_t tick_hz) {
    cycles_per_us = cpu_hz / 1000000u;
    period_us = 1000000u / tick_hz;
    reload = cycles_per_us * period_us - 1u;
    SYSTICK_CSR = 0;
    SYSTICK_RVR = reload;
    SYSTICK_CVR = 0;
    SYSTICK_CSR = SYSTICK_CSR_CLKSOURCE | SYSTICK_CSR_TICKINT | SYSTICK_CSR_ENABLE;
}

void systick_handler(void) { periods = periods + 1u; }

uint32_t systick_time_us(void) {
    uint32_t primask = cpu_irq_save();
    uint32_t n = periods;
    uint32_t cvr = SYSTICK_CVR;
    /* The counter may have wrapped after `periods` was read, with its interrupt still pending (masked here):
     * then the count is one period on and CVR must be read again on the new side of the wrap. */
    if (SCB_ICSR & SCB_ICSR_PENDSTSET) {
        n++;
        cvr = SYSTICK_CVR;
    }
    cpu_irq_restore(primask);
    /* SysTick counts down from reload to 0. */
    return n * period_us + (reload - cvr) / cycles_per_us;
}
