/* A host for vmp's own motion-platform protocol, revision 4 (protocol/vmp.md).
 *
 * C99, the POSIX socket API only, one header and one source file (vmp_client.c). Blocking
 * calls, one connection per `vmp_client`, not thread-safe (one thread per client, or a lock).
 * Every request sends one message and waits for its answer: the client numbers the messages,
 * does the UDP address-validation round trip and renews the proof (§2.1), and reports a
 * refusal as the spec's error code (§5.3).
 *
 * Return values: 0 on success; > 0 the controller refused (a `VMP_ERR_*` code of §5.3, with
 * `vmp_last_arg()` its argument); < 0 a failure of the link (`VMP_E_*`). `vmp_strerror()`
 * names either.
 */
#ifndef VMP_CLIENT_H
#define VMP_CLIENT_H

#include <stdint.h>
#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define VMP_MAX_ACTUATORS 64

/* Link failures (negative). */
#define VMP_E_TIMEOUT (-1)     /* no answer within the timeout */
#define VMP_E_UNREACHABLE (-2) /* nothing listens there (connection refused, ICMP) */
#define VMP_E_CLOSED (-3)      /* the TCP connection closed */
#define VMP_E_IO (-4)          /* another socket error (errno holds it) */
#define VMP_E_PROTOCOL (-5)    /* an answer this client cannot read */
#define VMP_E_ARG (-6)         /* a bad argument (too many targets, bad address) */
#define VMP_E_FAULT (-7)       /* vmp_wait_state: the platform went to fault */

/* The controller's refusals (positive), §5.3. */
enum vmp_error_code {
    VMP_ERR_BAD_VERSION = 1, VMP_ERR_UNKNOWN_TYPE, VMP_ERR_BAD_LENGTH, VMP_ERR_BAD_COUNT,
    VMP_ERR_NOT_FINITE, VMP_ERR_OUT_OF_REACH, VMP_ERR_STEP_TOO_LARGE, VMP_ERR_WRONG_STATE,
    VMP_ERR_NOT_COMMANDER, VMP_ERR_FAULTED, VMP_ERR_BAD_RATE, VMP_ERR_WRONG_DIRECTION,
    VMP_ERR_FRAME_TOO_LONG, VMP_ERR_STALE, VMP_ERR_BAD_FIELD, VMP_ERR_CLOSED
};

/* Feedback states (§5.1) and latched fault bits (§6.4). */
enum vmp_state { VMP_PARKED = 0, VMP_ENGAGING, VMP_ENGAGED, VMP_PARKING, VMP_FAULT };
#define VMP_FAULT_WATCHDOG 0x01u
#define VMP_FAULT_OUT_OF_REACH 0x02u
#define VMP_FAULT_STEP_TOO_LARGE 0x04u
#define VMP_FAULT_NOT_FINITE 0x08u
#define VMP_FAULT_HOST_LOST 0x10u
#define VMP_FLAG_COMMANDER 0x01u
#define VMP_FLAG_STREAMED 0x02u
#define VMP_FLAG_SHUTTING_DOWN 0x04u

typedef struct {
    double target, position, speed, effort;
    uint8_t flags;
} vmp_actuator;

typedef struct {
    uint32_t echo_seq;
    uint64_t echo_time;
    uint8_t state; /* enum vmp_state */
    uint8_t flags; /* VMP_FLAG_* */
    uint32_t faults; /* VMP_FAULT_* */
    double sim_time;
    double pose[6], twist[6], specific_force[3], angular_velocity[3];
    uint16_t n;
    vmp_actuator actuators[VMP_MAX_ACTUATORS];
} vmp_feedback;

typedef struct {
    uint8_t kind; /* 0 rotary (rad), 1 linear (m) */
    double min, max, max_speed, max_effort, neutral, park;
} vmp_actuator_description;

typedef struct {
    uint8_t dof, free_axes;
    uint16_t n;
    double controller_rate_hz, command_rate_hz, stream_max_hz;
    uint32_t watchdog_ms;
    double max_step, max_step_linear, max_step_angular;
    double reach[6][2], park_pose[6];
    char name[256];
    vmp_actuator_description actuators[VMP_MAX_ACTUATORS];
    int has_sensor_position;
    double sensor_position[3];
    uint32_t validation_lifetime_ms; /* 10000 when the controller is older than revision 4 */
} vmp_description;

typedef struct vmp_client vmp_client;

/* Open a client over UDP or TCP to host:port (numeric or a name); NULL on failure, with
 * *err (if not NULL) a VMP_E_* code. `timeout_ms` bounds every wait for an answer. */
vmp_client *vmp_open_udp(const char *host, uint16_t port, int timeout_ms, int *err);
vmp_client *vmp_open_tcp(const char *host, uint16_t port, int timeout_ms, int *err);
void vmp_close(vmp_client *c);

/* Renew the UDP address proof unprompted every half lifetime (default on). */
void vmp_set_renew(vmp_client *c, int on);

int vmp_describe(vmp_client *c, vmp_description *out);
int vmp_poll(vmp_client *c, vmp_feedback *out);     /* out may be NULL */
int vmp_engage(vmp_client *c, vmp_feedback *out);
int vmp_park(vmp_client *c, vmp_feedback *out);
int vmp_reset(vmp_client *c, vmp_feedback *out);
int vmp_pose(vmp_client *c, const double pose[6], vmp_feedback *out);
int vmp_targets(vmp_client *c, const double *targets, size_t n, vmp_feedback *out);
int vmp_subscribe(vmp_client *c, uint16_t rate_hz, vmp_feedback *out);
int vmp_unsubscribe(vmp_client *c, vmp_feedback *out);
/* The next streamed feedback (after vmp_subscribe), waiting at most timeout_ms. */
int vmp_read_stream(vmp_client *c, vmp_feedback *out, int timeout_ms);
/* Poll every period_ms until the state is `state`; VMP_E_FAULT if it becomes fault
 * meanwhile (unless waiting for it), VMP_E_TIMEOUT after timeout_ms. */
int vmp_wait_state(vmp_client *c, int state, int timeout_ms, int period_ms, vmp_feedback *out);

/* The argument of the last refusal (§5.3), and counters of the handshake. */
uint16_t vmp_last_arg(const vmp_client *c);
unsigned vmp_challenges(const vmp_client *c);
unsigned vmp_validates(const vmp_client *c);
/* A name for a return value: "out_of_reach", "timeout", … */
const char *vmp_strerror(int code);

#ifdef __cplusplus
}
#endif
#endif
