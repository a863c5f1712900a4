/* Test helpers: send a message to the core, and read back what it wrote, decoded. */
#ifndef HEXAPOD_TEST_WIRE_H
#define HEXAPOD_TEST_WIRE_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "hexapod/core.h"
#include "recording_board.h"

typedef struct {
    uint8_t type;
    uint16_t seq;
    uint8_t payload[HX_MAX_PAYLOAD];
    uint8_t len;
} sent_frame;

static inline void wire_send(hx_core *c, uint8_t type, uint16_t seq, const void *payload, size_t n) {
    uint8_t wire[HX_MAX_WIRE_FRAME];
    size_t len = hx_frame_encode(type, seq, (const uint8_t *)payload, n, wire);
    hx_core_rx(c, wire, len);
}

/* Decode everything the core wrote since the last call into out (up to max); returns the count, or -1 if a
 * written frame did not decode. */
static inline int wire_take(sent_frame *out, int max) {
    uint8_t buf[REC_UART_CAPACITY];
    size_t n = rec_take_uart(buf, sizeof buf), start = 0;
    int count = 0;
    for (size_t i = 0; i < n; i++) {
        if (buf[i] != 0) {
            continue;
        }
        hx_frame f;
        if (hx_frame_decode(buf + start, i - start, &f) != HX_DECODE_OK) {
            return -1;
        }
        if (count < max) {
            out[count].type = f.type;
            out[count].seq = f.seq;
            out[count].len = f.payload_len;
            memcpy(out[count].payload, f.payload, f.payload_len);
        }
        count++;
        start = i + 1;
    }
    return count;
}

#endif
