/* Independent watchdog (see iwdg.h). */
#include "iwdg.h"

#include "stm32f1/dbg.h"
#include "stm32f1/iwdg.h"

void iwdg_start(uint32_t timeout_ms) {
    uint32_t reload = timeout_ms * 10u; /* LSI / 4 = 10 kHz */
    if (reload < 1u) reload = 1u;
    if (reload > 0xFFFu) reload = 0xFFFu;
    DBG_CR |= DBG_CR_DBG_SLEEP | DBG_CR_DBG_IWDG_STOP;
    IWDG_KR = IWDG_KR_KEY_START; /* starts the LSI and the counter */
    IWDG_KR = IWDG_KR_KEY_ACCESS;
    IWDG_PR = IWDG_PR_PR_DIV4;
    IWDG_RLR = reload;
    /* PR and RLR are copied into the LSI's clock domain; they are written once, so no need to wait on SR. */
    IWDG_KR = IWDG_KR_KEY_RELOAD;
}

void iwdg_kick(void) { IWDG_KR = IWDG_KR_KEY_RELOAD; }
