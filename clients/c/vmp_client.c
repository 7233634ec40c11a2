/* A host for vmp's own protocol, revision 4: see vmp_client.h and protocol/vmp.md. */
#define _POSIX_C_SOURCE 200809L
#include "vmp_client.h"

#include <errno.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <time.h>
#include <unistd.h>

enum {
    T_TARGETS = 0x01, T_POSE, T_ENGAGE, T_PARK, T_RESET, T_SUBSCRIBE, T_UNSUBSCRIBE,
    T_DESCRIBE, T_POLL, T_VALIDATE,
    T_FEEDBACK = 0x81, T_DESCRIPTION, T_ERROR, T_CHALLENGE
};
#define MAX_MSG 8192
#define DEFAULT_LIFETIME_MS 10000u

struct vmp_client {
    int fd;
    int stream; /* TCP: length-prefixed */
    int timeout_ms;
    int renew;
    uint32_t seq;
    uint64_t token;
    int have_token;
    int64_t validated_at_ms; /* -1: never */
    uint32_t lifetime_ms;
    uint16_t last_arg;
    unsigned challenges, validates;
    /* TCP reassembly */
    uint8_t buf[2 * (MAX_MSG + 2)];
    size_t have;
    /* One streamed feedback read while waiting for a reply, kept for vmp_read_stream. */
    uint8_t held[MAX_MSG];
    size_t held_len;
};

/* ---- bytes ------------------------------------------------------------------------------ */

static void put_u16(uint8_t *b, uint16_t v) { b[0] = (uint8_t)v; b[1] = (uint8_t)(v >> 8); }
static void put_u32(uint8_t *b, uint32_t v) {
    for (int i = 0; i < 4; i++) b[i] = (uint8_t)(v >> (8 * i));
}
static void put_u64(uint8_t *b, uint64_t v) {
    for (int i = 0; i < 8; i++) b[i] = (uint8_t)(v >> (8 * i));
}
static void put_f64(uint8_t *b, double v) {
    uint64_t u;
    memcpy(&u, &v, 8);
    put_u64(b, u);
}
static uint16_t get_u16(const uint8_t *b) { return (uint16_t)(b[0] | (b[1] << 8)); }
static uint32_t get_u32(const uint8_t *b) {
    uint32_t v = 0;
    for (int i = 3; i >= 0; i--) v = (v << 8) | b[i];
    return v;
}
static uint64_t get_u64(const uint8_t *b) {
    uint64_t v = 0;
    for (int i = 7; i >= 0; i--) v = (v << 8) | b[i];
    return v;
}
static double get_f64(const uint8_t *b) {
    uint64_t u = get_u64(b);
    double v;
    memcpy(&v, &u, 8);
    return v;
}

static int64_t now_ms(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000 + t.tv_nsec / 1000000;
}
static uint64_t now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint64_t)t.tv_sec * 1000000000u + (uint64_t)t.tv_nsec;
}

static size_t header(uint8_t *b, uint8_t type, uint32_t seq, uint64_t stamp) {
    b[0] = 'V';
    b[1] = 'M';
    b[2] = 1;
    b[3] = type;
    put_u32(b + 4, seq);
    put_u64(b + 8, stamp);
    return 16;
}

/* ---- opening ---------------------------------------------------------------------------- */

static vmp_client *open_client(const char *host, uint16_t port, int timeout_ms, int stream,
                               int *err) {
    char service[8];
    struct addrinfo hints, *res = NULL, *ai;
    int fd = -1, code = VMP_E_ARG;
    snprintf(service, sizeof service, "%u", (unsigned)port);
    memset(&hints, 0, sizeof hints);
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = stream ? SOCK_STREAM : SOCK_DGRAM;
    if (getaddrinfo(host, service, &hints, &res) != 0) {
        if (err) *err = VMP_E_ARG;
        return NULL;
    }
    for (ai = res; ai; ai = ai->ai_next) {
        fd = socket(ai->ai_family, ai->ai_socktype, ai->ai_protocol);
        if (fd < 0) {
            code = VMP_E_IO;
            continue;
        }
        /* Connected UDP too: the kernel then reports a closed port (ICMP) as ECONNREFUSED. */
        if (connect(fd, ai->ai_addr, ai->ai_addrlen) == 0) break;
        code = (errno == ECONNREFUSED) ? VMP_E_UNREACHABLE : VMP_E_IO;
        close(fd);
        fd = -1;
    }
    freeaddrinfo(res);
    if (fd < 0) {
        if (err) *err = code;
        return NULL;
    }
    if (stream) {
        int one = 1;
        setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    }
    vmp_client *c = calloc(1, sizeof *c);
    if (!c) {
        close(fd);
        if (err) *err = VMP_E_IO;
        return NULL;
    }
    c->fd = fd;
    c->stream = stream;
    c->timeout_ms = timeout_ms > 0 ? timeout_ms : 1000;
    c->renew = 1;
    c->validated_at_ms = -1;
    c->lifetime_ms = DEFAULT_LIFETIME_MS;
    if (err) *err = 0;
    return c;
}

vmp_client *vmp_open_udp(const char *host, uint16_t port, int timeout_ms, int *err) {
    return open_client(host, port, timeout_ms, 0, err);
}
vmp_client *vmp_open_tcp(const char *host, uint16_t port, int timeout_ms, int *err) {
    return open_client(host, port, timeout_ms, 1, err);
}
void vmp_close(vmp_client *c) {
    if (!c) return;
    close(c->fd);
    free(c);
}
void vmp_set_renew(vmp_client *c, int on) { c->renew = on; }
uint16_t vmp_last_arg(const vmp_client *c) { return c->last_arg; }
unsigned vmp_challenges(const vmp_client *c) { return c->challenges; }
unsigned vmp_validates(const vmp_client *c) { return c->validates; }

/* ---- the link --------------------------------------------------------------------------- */

static int send_msg(vmp_client *c, const uint8_t *m, size_t len) {
    uint8_t framed[MAX_MSG + 2];
    const uint8_t *p = m;
    size_t n = len;
    if (c->stream) {
        put_u16(framed, (uint16_t)len);
        memcpy(framed + 2, m, len);
        p = framed;
        n = len + 2;
    }
    while (n > 0) {
        ssize_t k = send(c->fd, p, n, MSG_NOSIGNAL);
        if (k < 0) {
            if (errno == EINTR) continue;
            if (errno == ECONNREFUSED) return VMP_E_UNREACHABLE;
            if (errno == EPIPE || errno == ECONNRESET) return VMP_E_CLOSED;
            return VMP_E_IO;
        }
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

/* One whole message into m (at most MAX_MSG), waiting until `deadline` (ms); its length. */
static int recv_msg(vmp_client *c, uint8_t *m, int64_t deadline) {
    for (;;) {
        if (c->stream && c->have >= 2) {
            size_t n = get_u16(c->buf);
            if (n > MAX_MSG) return VMP_E_PROTOCOL;
            if (c->have >= n + 2) {
                memcpy(m, c->buf + 2, n);
                memmove(c->buf, c->buf + 2 + n, c->have - n - 2);
                c->have -= n + 2;
                return (int)n;
            }
        }
        int64_t left = deadline - now_ms();
        if (left <= 0) return VMP_E_TIMEOUT;
        struct pollfd p = {c->fd, POLLIN, 0};
        int r = poll(&p, 1, (int)left);
        if (r < 0) {
            if (errno == EINTR) continue;
            return VMP_E_IO;
        }
        if (r == 0) return VMP_E_TIMEOUT;
        ssize_t k;
        if (c->stream) {
            k = recv(c->fd, c->buf + c->have, sizeof c->buf - c->have, 0);
            if (k == 0) return VMP_E_CLOSED;
        } else {
            k = recv(c->fd, m, MAX_MSG, 0);
        }
        if (k < 0) {
            if (errno == EINTR || errno == EAGAIN) continue;
            if (errno == ECONNREFUSED) return VMP_E_UNREACHABLE;
            if (errno == ECONNRESET) return VMP_E_CLOSED;
            return VMP_E_IO;
        }
        if (c->stream) {
            c->have += (size_t)k;
            continue;
        }
        return (int)k;
    }
}

static void parse_feedback(const uint8_t *b, size_t len, vmp_feedback *f) {
    f->echo_seq = get_u32(b + 16);
    f->echo_time = get_u64(b + 20);
    f->state = b[28];
    f->flags = b[29];
    f->n = get_u16(b + 30);
    f->faults = get_u32(b + 32);
    f->sim_time = get_f64(b + 36);
    for (int i = 0; i < 6; i++) f->pose[i] = get_f64(b + 44 + 8 * i);
    for (int i = 0; i < 6; i++) f->twist[i] = get_f64(b + 92 + 8 * i);
    for (int i = 0; i < 3; i++) f->specific_force[i] = get_f64(b + 140 + 8 * i);
    for (int i = 0; i < 3; i++) f->angular_velocity[i] = get_f64(b + 164 + 8 * i);
    if (f->n > VMP_MAX_ACTUATORS) f->n = VMP_MAX_ACTUATORS;
    for (size_t i = 0; i < f->n && 188 + 33 * (i + 1) <= len; i++) {
        const uint8_t *a = b + 188 + 33 * i;
        f->actuators[i].target = get_f64(a);
        f->actuators[i].position = get_f64(a + 8);
        f->actuators[i].speed = get_f64(a + 16);
        f->actuators[i].effort = get_f64(a + 24);
        f->actuators[i].flags = a[32];
    }
}

static int parse_description(const uint8_t *b, size_t len, vmp_description *d) {
    size_t n = get_u16(b + 30), l = b[228], at;
    if (n > VMP_MAX_ACTUATORS || len < 229 + l + 49 * n) return VMP_E_PROTOCOL;
    d->dof = b[28];
    d->free_axes = b[29];
    d->n = (uint16_t)n;
    d->controller_rate_hz = get_f64(b + 32);
    d->command_rate_hz = get_f64(b + 40);
    d->stream_max_hz = get_f64(b + 48);
    d->watchdog_ms = get_u32(b + 56);
    d->max_step = get_f64(b + 60);
    d->max_step_linear = get_f64(b + 68);
    d->max_step_angular = get_f64(b + 76);
    for (int k = 0; k < 6; k++) {
        d->reach[k][0] = get_f64(b + 84 + 16 * k);
        d->reach[k][1] = get_f64(b + 92 + 16 * k);
        d->park_pose[k] = get_f64(b + 180 + 8 * k);
    }
    memcpy(d->name, b + 229, l);
    d->name[l] = 0;
    at = 229 + l;
    for (size_t i = 0; i < n; i++, at += 49) {
        vmp_actuator_description *a = &d->actuators[i];
        a->kind = b[at];
        a->min = get_f64(b + at + 1);
        a->max = get_f64(b + at + 9);
        a->max_speed = get_f64(b + at + 17);
        a->max_effort = get_f64(b + at + 25);
        a->neutral = get_f64(b + at + 33);
        a->park = get_f64(b + at + 41);
    }
    d->has_sensor_position = len >= at + 24;
    for (int k = 0; k < 3; k++)
        d->sensor_position[k] = d->has_sensor_position ? get_f64(b + at + 8 * k) : 0.0;
    at += 24;
    d->validation_lifetime_ms = len >= at + 4 ? get_u32(b + at) : DEFAULT_LIFETIME_MS;
    return 0;
}

/* Send m (its header's seq and stamp given) and wait for the answer that echoes them; the
 * answer in ans, its length returned. Streamed feedback read meanwhile is kept (the latest). */
static int exchange_once(vmp_client *c, const uint8_t *m, size_t len, uint32_t seq,
                         uint64_t stamp, uint8_t *ans) {
    int r = send_msg(c, m, len);
    if (r < 0) return r;
    int64_t deadline = now_ms() + c->timeout_ms;
    for (;;) {
        int k = recv_msg(c, ans, deadline);
        if (k < 0) return k;
        if (k < 16 || ans[0] != 'V' || ans[1] != 'M') continue;
        uint8_t ty = ans[3];
        if (ty == T_CHALLENGE) {
            if (get_u32(ans + 4) == seq) return k;
            continue;
        }
        if (k < 32) continue;
        if (ty == T_ERROR && ans[28] == VMP_ERR_CLOSED) return VMP_E_CLOSED;
        if (ty == T_FEEDBACK && (ans[29] & VMP_FLAG_STREAMED)) {
            memcpy(c->held, ans, (size_t)k);
            c->held_len = (size_t)k;
            continue;
        }
        if (get_u32(ans + 16) == seq && get_u64(ans + 20) == stamp) return k;
    }
}

/* validate with the last token: 1 proved, 0 challenged anew (token replaced), < 0 failure. */
static int validate(vmp_client *c) {
    uint8_t m[24], ans[MAX_MSG];
    uint32_t seq = ++c->seq;
    uint64_t stamp = now_ns();
    header(m, T_VALIDATE, seq, stamp);
    put_u64(m + 16, c->token);
    c->validates++;
    int k = exchange_once(c, m, sizeof m, seq, stamp, ans);
    if (k < 0) return k;
    if (ans[3] == T_CHALLENGE) {
        c->token = get_u64(ans + 8);
        return 0;
    }
    if (ans[3] == T_FEEDBACK) {
        c->validated_at_ms = now_ms();
        return 1;
    }
    return VMP_E_PROTOCOL;
}

/* One request: handshake, renewal and refusals done here. `ans` receives the answer. */
static int request(vmp_client *c, uint8_t type, const uint8_t *body, size_t body_len,
                   uint8_t *ans, int *ans_len) {
    uint8_t m[16 + 2 + 8 * VMP_MAX_ACTUATORS];
    if (!c->stream && c->renew && c->have_token && c->validated_at_ms >= 0 &&
        now_ms() - c->validated_at_ms > (int64_t)c->lifetime_ms / 2) {
        /* Renew unprompted (§2.1); a challenge in answer brings a fresh token. */
        int r = validate(c);
        if (r == 0) r = validate(c);
        if (r < 0) return r;
    }
    uint32_t seq = ++c->seq;
    uint64_t stamp = now_ns();
    header(m, type, seq, stamp);
    memcpy(m + 16, body, body_len);
    int k = 0;
    for (int attempt = 0; attempt < 4; attempt++) {
        k = exchange_once(c, m, 16 + body_len, seq, stamp, ans);
        if (k < 0) return k;
        if (ans[3] != T_CHALLENGE) break;
        /* Not acted on: validate with its token, send the same message again (§2.1). */
        c->challenges++;
        c->token = get_u64(ans + 8);
        c->have_token = 1;
        int r = validate(c);
        if (r < 0) return r;
        k = -1;
    }
    if (k < 0) return VMP_E_TIMEOUT;
    *ans_len = k;
    if (ans[3] == T_ERROR) {
        c->last_arg = get_u16(ans + 30);
        return ans[28] ? ans[28] : VMP_E_PROTOCOL;
    }
    return 0;
}

static int feedback_request(vmp_client *c, uint8_t type, const uint8_t *body, size_t len,
                            vmp_feedback *out) {
    uint8_t ans[MAX_MSG];
    int n = 0;
    int r = request(c, type, body, len, ans, &n);
    if (r != 0) return r;
    if (ans[3] != T_FEEDBACK || n < 188) return VMP_E_PROTOCOL;
    if (out) parse_feedback(ans, (size_t)n, out);
    return 0;
}

/* ---- the operations --------------------------------------------------------------------- */

int vmp_describe(vmp_client *c, vmp_description *out) {
    uint8_t ans[MAX_MSG];
    int n = 0;
    int r = request(c, T_DESCRIBE, NULL, 0, ans, &n);
    if (r != 0) return r;
    if (ans[3] != T_DESCRIPTION || n < 229) return VMP_E_PROTOCOL;
    vmp_description tmp;
    vmp_description *d = out ? out : &tmp;
    r = parse_description(ans, (size_t)n, d);
    if (r == 0) c->lifetime_ms = d->validation_lifetime_ms;
    return r;
}
int vmp_poll(vmp_client *c, vmp_feedback *o) { return feedback_request(c, T_POLL, NULL, 0, o); }
int vmp_engage(vmp_client *c, vmp_feedback *o) {
    return feedback_request(c, T_ENGAGE, NULL, 0, o);
}
int vmp_park(vmp_client *c, vmp_feedback *o) { return feedback_request(c, T_PARK, NULL, 0, o); }
int vmp_reset(vmp_client *c, vmp_feedback *o) {
    return feedback_request(c, T_RESET, NULL, 0, o);
}
int vmp_unsubscribe(vmp_client *c, vmp_feedback *o) {
    return feedback_request(c, T_UNSUBSCRIBE, NULL, 0, o);
}
int vmp_pose(vmp_client *c, const double pose[6], vmp_feedback *o) {
    uint8_t b[48];
    for (int i = 0; i < 6; i++) put_f64(b + 8 * i, pose[i]);
    return feedback_request(c, T_POSE, b, sizeof b, o);
}
int vmp_targets(vmp_client *c, const double *t, size_t n, vmp_feedback *o) {
    uint8_t b[2 + 8 * VMP_MAX_ACTUATORS];
    if (n > VMP_MAX_ACTUATORS) return VMP_E_ARG;
    put_u16(b, (uint16_t)n);
    for (size_t i = 0; i < n; i++) put_f64(b + 2 + 8 * i, t[i]);
    return feedback_request(c, T_TARGETS, b, 2 + 8 * n, o);
}
int vmp_subscribe(vmp_client *c, uint16_t rate_hz, vmp_feedback *o) {
    uint8_t b[2];
    put_u16(b, rate_hz);
    return feedback_request(c, T_SUBSCRIBE, b, sizeof b, o);
}

int vmp_read_stream(vmp_client *c, vmp_feedback *out, int timeout_ms) {
    uint8_t m[MAX_MSG];
    if (c->held_len) {
        parse_feedback(c->held, c->held_len, out);
        c->held_len = 0;
        return 0;
    }
    int64_t deadline = now_ms() + timeout_ms;
    for (;;) {
        int k = recv_msg(c, m, deadline);
        if (k < 0) return k;
        if (k >= 188 && m[0] == 'V' && m[1] == 'M' && m[3] == T_FEEDBACK &&
            (m[29] & VMP_FLAG_STREAMED)) {
            parse_feedback(m, (size_t)k, out);
            return 0;
        }
    }
}

int vmp_wait_state(vmp_client *c, int state, int timeout_ms, int period_ms, vmp_feedback *out) {
    vmp_feedback tmp;
    vmp_feedback *f = out ? out : &tmp;
    int64_t end = now_ms() + timeout_ms;
    for (;;) {
        int r = vmp_poll(c, f);
        if (r != 0) return r;
        if (f->state == state) return 0;
        if (f->state == VMP_FAULT && state != VMP_FAULT) return VMP_E_FAULT;
        if (now_ms() > end) return VMP_E_TIMEOUT;
        struct timespec t = {period_ms / 1000, (long)(period_ms % 1000) * 1000000L};
        nanosleep(&t, NULL);
    }
}

const char *vmp_strerror(int code) {
    static const char *const refusals[] = {
        "ok", "bad_version", "unknown_type", "bad_length", "bad_count", "not_finite",
        "out_of_reach", "step_too_large", "wrong_state", "not_commander", "faulted",
        "bad_rate", "wrong_direction", "frame_too_long", "stale", "bad_field", "closed"};
    static const char *const links[] = {"ok", "timeout", "unreachable", "connection_closed",
                                        "io", "protocol", "bad_argument", "fault_latched"};
    if (code >= 0 && code <= VMP_ERR_CLOSED) return refusals[code];
    if (code < 0 && code >= VMP_E_FAULT) return links[-code];
    return "unknown";
}
