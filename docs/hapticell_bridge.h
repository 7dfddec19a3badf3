/*
 * hapticell_bridge.h - the hapticell device protocol, version 1, for C and
 * C++ device bridges (CHAI3D, OpenHaptics, libnifalcon programs).
 *
 * Header-only. The protocol is described in docs/device-protocol.md: fixed
 * size little-endian UDP datagrams; the bridge sends hc_state packets (80
 * bytes) to the runtime (default 127.0.0.1:47800) and receives hc_force
 * packets (64 bytes). Encode and decode through the functions below: they
 * write and read bytes explicitly, so they are correct on any host byte
 * order and need no struct packing.
 *
 * A bridge loop, in outline (POSIX sockets):
 *
 *     int s = socket(AF_INET, SOCK_DGRAM, 0);
 *     struct sockaddr_in rt = {0};
 *     rt.sin_family = AF_INET; rt.sin_port = htons(HC_DEFAULT_PORT);
 *     rt.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
 *     fcntl(s, F_SETFL, O_NONBLOCK);
 *     uint64_t seq = 0;
 *     for (;;) {                                     // at the device rate, e.g. 1 kHz
 *         hc_state st = {0};
 *         st.seq = ++seq;
 *         st.timestamp_us = my_monotonic_us();
 *         read_device(st.position_m, st.velocity_m_s, &st.buttons);
 *         uint8_t out[HC_STATE_LEN];
 *         hc_encode_state(&st, out);
 *         sendto(s, out, sizeof out, 0, (struct sockaddr *)&rt, sizeof rt);
 *         uint8_t in[256]; hc_force f;
 *         ssize_t n;
 *         while ((n = recv(s, in, sizeof in, 0)) > 0)
 *             if (hc_decode_force(in, (size_t)n, &f) == 0) last = f, last_us = my_monotonic_us();
 *         if (my_monotonic_us() - last_us > 100000) zero_device_force();   // runtime gone
 *         else render_force(last.force_n);
 *     }
 */
#ifndef HAPTICELL_BRIDGE_H
#define HAPTICELL_BRIDGE_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#ifdef __cplusplus
extern "C" {
#endif

#define HC_MAGIC_0 'H'
#define HC_MAGIC_1 'C'
#define HC_MAGIC_2 'E'
#define HC_MAGIC_3 'L'
#define HC_VERSION 1u
#define HC_KIND_STATE 1u
#define HC_KIND_FORCE 2u
#define HC_STATE_LEN 80u
#define HC_FORCE_LEN 64u
#define HC_DEFAULT_PORT 47800

/* Status bits of a force packet. */
#define HC_STATUS_ACTIVE 1u  /* the force is live (safety gain above zero) */
#define HC_STATUS_TRIPPED 2u /* the watchdog tripped: zero until reset */
#define HC_STATUS_SILENT 4u  /* the runtime hears nothing from this bridge */
#define HC_STATUS_CONTACT 8u /* the tool touches the tissue */

/* Bridge to runtime: the device state. */
typedef struct hc_state {
    uint64_t seq;          /* starts at 1, +1 per packet */
    uint64_t timestamp_us; /* bridge monotonic clock (us) */
    double position_m[3];  /* tool position (m), device frame */
    double velocity_m_s[3];/* tool velocity (m/s) */
    uint32_t buttons;      /* bit 0 = first button */
} hc_state;

/* Runtime to bridge: the force to render. */
typedef struct hc_force {
    uint64_t seq;          /* runtime tick sequence number */
    uint64_t timestamp_us; /* runtime monotonic clock (us) */
    uint64_t echo_seq;     /* last state seq the runtime accepted */
    double force_n[3];     /* force (N), device frame, within the device maximum */
    uint32_t status;       /* HC_STATUS_* bits */
} hc_force;

static inline void hc_put_u16(uint8_t *b, uint16_t v) {
    b[0] = (uint8_t)v;
    b[1] = (uint8_t)(v >> 8);
}
static inline void hc_put_u32(uint8_t *b, uint32_t v) {
    for (int i = 0; i < 4; i++) b[i] = (uint8_t)(v >> (8 * i));
}
static inline void hc_put_u64(uint8_t *b, uint64_t v) {
    for (int i = 0; i < 8; i++) b[i] = (uint8_t)(v >> (8 * i));
}
static inline void hc_put_f64(uint8_t *b, double d) {
    uint64_t v;
    memcpy(&v, &d, 8);
    hc_put_u64(b, v);
}
static inline uint16_t hc_get_u16(const uint8_t *b) {
    return (uint16_t)(b[0] | (b[1] << 8));
}
static inline uint32_t hc_get_u32(const uint8_t *b) {
    uint32_t v = 0;
    for (int i = 0; i < 4; i++) v |= (uint32_t)b[i] << (8 * i);
    return v;
}
static inline uint64_t hc_get_u64(const uint8_t *b) {
    uint64_t v = 0;
    for (int i = 0; i < 8; i++) v |= (uint64_t)b[i] << (8 * i);
    return v;
}
static inline double hc_get_f64(const uint8_t *b) {
    uint64_t v = hc_get_u64(b);
    double d;
    memcpy(&d, &v, 8);
    return d;
}
static inline void hc_put_header(uint8_t *b, uint16_t kind) {
    b[0] = HC_MAGIC_0; b[1] = HC_MAGIC_1; b[2] = HC_MAGIC_2; b[3] = HC_MAGIC_3;
    hc_put_u16(b + 4, HC_VERSION);
    hc_put_u16(b + 6, kind);
}

/* Writes the 80 bytes of a state packet into out. */
static inline void hc_encode_state(const hc_state *s, uint8_t out[HC_STATE_LEN]) {
    memset(out, 0, HC_STATE_LEN);
    hc_put_header(out, HC_KIND_STATE);
    hc_put_u64(out + 8, s->seq);
    hc_put_u64(out + 16, s->timestamp_us);
    for (int i = 0; i < 3; i++) {
        hc_put_f64(out + 24 + 8 * i, s->position_m[i]);
        hc_put_f64(out + 48 + 8 * i, s->velocity_m_s[i]);
    }
    hc_put_u32(out + 72, s->buttons);
}

/* Decodes a force packet of n bytes. Returns 0 on success; -1 wrong length,
 * -2 wrong magic, -3 wrong version, -4 wrong kind, -5 non-finite force. */
static inline int hc_decode_force(const uint8_t *b, size_t n, hc_force *f) {
    if (n != HC_FORCE_LEN) return -1;
    if (b[0] != HC_MAGIC_0 || b[1] != HC_MAGIC_1 || b[2] != HC_MAGIC_2 || b[3] != HC_MAGIC_3)
        return -2;
    if (hc_get_u16(b + 4) != HC_VERSION) return -3;
    if (hc_get_u16(b + 6) != HC_KIND_FORCE) return -4;
    f->seq = hc_get_u64(b + 8);
    f->timestamp_us = hc_get_u64(b + 16);
    f->echo_seq = hc_get_u64(b + 24);
    for (int i = 0; i < 3; i++) {
        f->force_n[i] = hc_get_f64(b + 32 + 8 * i);
        /* x != x is NaN; the bound catches infinities. */
        if (f->force_n[i] != f->force_n[i] || f->force_n[i] > 1e300 || f->force_n[i] < -1e300)
            return -5;
    }
    f->status = hc_get_u32(b + 56);
    return 0;
}

#ifdef __cplusplus
}
#endif

#endif /* HAPTICELL_BRIDGE_H */
