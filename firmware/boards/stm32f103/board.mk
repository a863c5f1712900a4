# The STM32F103 board (C8 and ZET6): register-level drivers, no vendor library. See firmware/Makefile for the
# contract. make -C firmware stm32f103 [BAUD=115200] [PWM_HZ=333] builds build/stm32f103/hexapod-fw.elf, .bin and .hex.
# 1 Mbaud by default, as the daemon's link.baud: 500 Hz needs it (docs/protocol.md section 8). 72 MHz / 16 / 1 M = 4.5, exact.
BAUD          ?= 1000000
# Servo frame rate: 50 Hz for analog servos, up to 333 Hz for digital ones.
PWM_HZ        ?= 50
STM32_DIR     := boards/stm32f103
# The parts every STM32 build shares (the qemu board takes them from here too).
STM32_COMMON_SRCS := $(STM32_DIR)/startup.c $(STM32_DIR)/mcu.c $(STM32_DIR)/systick.c $(STM32_DIR)/usart.c
STM32_CPU     := -mcpu=cortex-m3 -mthumb -mfloat-abi=soft

BOARD_CC      := arm-none-eabi-gcc
BOARD_SRCS    := $(STM32_COMMON_SRCS) $(STM32_DIR)/board.c $(STM32_DIR)/clock.c $(STM32_DIR)/gpio.c \
                 $(STM32_DIR)/pins.c $(STM32_DIR)/pwm.c $(STM32_DIR)/adc.c $(STM32_DIR)/iwdg.c
BOARD_CFLAGS  := $(STM32_CPU) -Os -g -ffreestanding -I$(FW)/$(STM32_DIR) -I$(FW)/$(STM32_DIR)/include \
                 -DHEXAPOD_BAUD=$(BAUD)u -DHEXAPOD_PWM_HZ=$(PWM_HZ)
# nano.specs and nosys.specs: newlib-nano for the few libc functions the core may use (memcpy, memset) and
# stubs for the system calls nothing here makes; libgcc for 64-bit division.
BOARD_LDFLAGS := -nostartfiles --specs=nano.specs --specs=nosys.specs -L$(FW)/$(STM32_DIR) \
                 -T$(FW)/$(STM32_DIR)/stm32f103c8.ld -Wl,-Map=$(BUILD)/$(BOARD)/hexapod-fw.map -lgcc
BOARD_EXE     := hexapod-fw.elf
BOARD_OBJCOPY := arm-none-eabi-objcopy
BOARD_SIZE    := arm-none-eabi-size
BOARD_DEPS    := $(FW)/$(STM32_DIR)/stm32f103c8.ld $(FW)/$(STM32_DIR)/sections.ld
