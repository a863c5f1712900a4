# The host board: the core on a PC with simulated servos and pots (see the contract in firmware/Makefile).
BOARD_CC      := $(HOST_CC)
BOARD_SRCS    := boards/host/main.c boards/host/plant.c
BOARD_CFLAGS  := -O2 -g -I$(FW)/boards/host
BOARD_LDFLAGS :=
BOARD_EXE     := hexapod-fw
