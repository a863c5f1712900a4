# The STM32 build for QEMU's stm32vldiscovery machine (see boards/qemu/board.c and firmware/Makefile's contract):
# the stm32f103 board's startup, USART1 and SysTick code, with the host board's simulated servos and pots in
# place of the timers and the ADC that QEMU does not model.
BAUD          ?= 115200
STM32_DIR     := boards/stm32f103
QEMU_DIR      := boards/qemu
STM32_CPU     := -mcpu=cortex-m3 -mthumb -mfloat-abi=soft

BOARD_CC      := arm-none-eabi-gcc
BOARD_SRCS    := $(STM32_DIR)/startup.c $(STM32_DIR)/mcu.c $(STM32_DIR)/systick.c $(STM32_DIR)/usart.c \
                 $(STM32_DIR)/clock.c $(QEMU_DIR)/board.c boards/host/plant.c
BOARD_CFLAGS  := $(STM32_CPU) -Os -g -ffreestanding -I$(FW)/$(QEMU_DIR) -I$(FW)/$(STM32_DIR) \
                 -I$(FW)/$(STM32_DIR)/include -I$(FW)/boards/host -DCLOCK_NO_READY_WAIT -DHEXAPOD_BAUD=$(BAUD)u
BOARD_LDFLAGS := -nostartfiles --specs=nano.specs --specs=nosys.specs -L$(FW)/$(STM32_DIR) \
                 -T$(FW)/$(QEMU_DIR)/stm32f100rb.ld -Wl,-Map=$(BUILD)/$(BOARD)/hexapod-fw.map -lgcc
BOARD_EXE     := hexapod-fw.elf
BOARD_SIZE    := arm-none-eabi-size
BOARD_DEPS    := $(FW)/$(QEMU_DIR)/stm32f100rb.ld $(FW)/$(STM32_DIR)/sections.ld
