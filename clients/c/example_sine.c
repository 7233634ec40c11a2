/* An example host: describe, engage, a sine in heave for a while, read the feedback, park.
 *
 *   cc -std=c99 -O2 example_sine.c vmp_client.c -o example_sine -lm
 *   ./example_sine [udp|tcp] [HOST] [PORT] [SECONDS] [CASE]
 *
 * CASE (for the tests; default "session"): "unreachable", "bad_pose", "watchdog", "lapsed".
 * Prints `PASS name: detail` per check; exits 1 on the first failure.
 */
#define _POSIX_C_SOURCE 200809L
#include "vmp_client.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define PI 3.14159265358979323846

static void sleep_ms(int ms) {
    struct timespec t = {ms / 1000, (long)(ms % 1000) * 1000000L};
    nanosleep(&t, NULL);
}

static int fail(const char *what, int r) {
    fprintf(stderr, "FAIL %s: %s (%d)\n", what, vmp_strerror(r), r);
    return 1;
}

static int session(vmp_client *c, double seconds) {
    vmp_description d;
    vmp_feedback fb;
    int r = vmp_describe(c, &d);
    if (r) return fail("describe", r);
    printf("PASS describe: %s, %u actuators, watchdog %u ms, lifetime %u ms\n", d.name,
           (unsigned)d.n, (unsigned)d.watchdog_ms, (unsigned)d.validation_lifetime_ms);
    if ((r = vmp_engage(c, NULL)) || (r = vmp_wait_state(c, VMP_ENGAGED, 30000, 50, &fb)))
        return fail("engage", r);
    printf("PASS engage: engaged\n");
    double top = 0.0;
    int steps = (int)(seconds * 100);
    for (int k = 0; k < steps; k++) {
        double pose[6] = {0, 0, 0.01 * sin(2 * PI * 0.5 * k / 100.0), 0, 0, 0};
        if ((r = vmp_pose(c, pose, &fb))) return fail("pose", r);
        if (fb.pose[2] > top) top = fb.pose[2];
        sleep_ms(10);
    }
    if ((r = vmp_poll(c, &fb))) return fail("poll", r);
    if (fb.state != VMP_ENGAGED || fb.faults != 0 || top < 0.002) {
        fprintf(stderr, "FAIL poses: state %u faults 0x%x top %f\n", fb.state,
                (unsigned)fb.faults, top);
        return 1;
    }
    printf("PASS poses: %d accepted, highest heave %.4f m, sim time %.3f s\n", steps, top,
           fb.sim_time);
    if ((r = vmp_park(c, NULL)) || (r = vmp_wait_state(c, VMP_PARKED, 30000, 50, &fb)))
        return fail("park", r);
    printf("PASS park: parked\n");
    return 0;
}

static int bad_pose(vmp_client *c) {
    vmp_feedback fb;
    int r;
    if ((r = vmp_engage(c, NULL)) || (r = vmp_wait_state(c, VMP_ENGAGED, 30000, 50, &fb)))
        return fail("engage", r);
    double far[6] = {0, 0, 5.0, 0, 0, 0};
    r = vmp_pose(c, far, NULL);
    if (r != VMP_ERR_STEP_TOO_LARGE) return fail("bad pose refused", r);
    printf("PASS bad pose: %s, arg %u\n", vmp_strerror(r), (unsigned)vmp_last_arg(c));
    if ((r = vmp_poll(c, &fb))) return fail("poll", r);
    if (!(fb.faults & VMP_FAULT_STEP_TOO_LARGE) || fb.state != VMP_ENGAGED)
        return fail("fault latched", VMP_E_PROTOCOL);
    printf("PASS fault latched: 0x%x, still engaged\n", (unsigned)fb.faults);
    if ((r = vmp_park(c, NULL)) || (r = vmp_wait_state(c, VMP_PARKED, 30000, 50, &fb)))
        return fail("park", r);
    r = vmp_engage(c, NULL);
    if (r != VMP_ERR_FAULTED) return fail("engage refused", r);
    printf("PASS engage refused: %s\n", vmp_strerror(r));
    if ((r = vmp_reset(c, &fb)) || fb.faults) return fail("reset", r);
    printf("PASS reset: faults cleared\n");
    return 0;
}

static int watchdog(vmp_client *c) {
    vmp_description d;
    vmp_feedback fb;
    int r;
    if ((r = vmp_describe(c, &d))) return fail("describe", r);
    if ((r = vmp_engage(c, NULL)) || (r = vmp_wait_state(c, VMP_ENGAGED, 30000, 50, &fb)))
        return fail("engage", r);
    sleep_ms((int)(2 * d.watchdog_ms));
    if ((r = vmp_poll(c, &fb))) return fail("poll", r);
    if (fb.state != VMP_FAULT || !(fb.faults & VMP_FAULT_WATCHDOG))
        return fail("watchdog", VMP_E_PROTOCOL);
    printf("PASS watchdog: fault, faults 0x%x after %u ms of silence\n", (unsigned)fb.faults,
           (unsigned)(2 * d.watchdog_ms));
    double home[6] = {0, 0, 0, 0, 0, 0};
    r = vmp_pose(c, home, NULL);
    if (r != VMP_ERR_WRONG_STATE) return fail("pose after watchdog", r);
    printf("PASS pose after watchdog: %s\n", vmp_strerror(r));
    if ((r = vmp_reset(c, NULL)) || (r = vmp_wait_state(c, VMP_PARKED, 30000, 50, NULL)))
        return fail("recover", r);
    printf("PASS recovered: reset, parked\n");
    return 0;
}

static int lapsed(vmp_client *c) {
    vmp_description d;
    int r;
    vmp_set_renew(c, 0);
    if ((r = vmp_describe(c, &d))) return fail("describe", r);
    unsigned before = vmp_challenges(c);
    sleep_ms((int)(d.validation_lifetime_ms * 3 / 2));
    if ((r = vmp_poll(c, NULL))) return fail("poll after lapse", r);
    if (vmp_challenges(c) != before + 1) return fail("challenged again", VMP_E_PROTOCOL);
    printf("PASS lapsed proof: challenged after %u ms, re-validated\n",
           (unsigned)(d.validation_lifetime_ms * 3 / 2));
    vmp_set_renew(c, 1);
    before = vmp_challenges(c);
    int64_t polls = (int64_t)d.validation_lifetime_ms * 3 / 50;
    for (int64_t k = 0; k < polls; k++) {
        if ((r = vmp_poll(c, NULL))) return fail("poll with renewal", r);
        sleep_ms(50);
    }
    if (vmp_challenges(c) != before) return fail("renewal", VMP_E_PROTOCOL);
    printf("PASS renewal: %u validates, no challenge over %u ms\n", vmp_validates(c),
           (unsigned)(d.validation_lifetime_ms * 3));
    return 0;
}

int main(int argc, char **argv) {
    const char *transport = argc > 1 ? argv[1] : "udp";
    const char *host = argc > 2 ? argv[2] : "127.0.0.1";
    uint16_t port = (uint16_t)(argc > 3 ? atoi(argv[3]) : 7400);
    double seconds = argc > 4 ? atof(argv[4]) : 10.0;
    const char *which = argc > 5 ? argv[5] : "session";
    int err = 0;
    vmp_client *c = strcmp(transport, "tcp") == 0 ? vmp_open_tcp(host, port, 500, &err)
                                                  : vmp_open_udp(host, port, 500, &err);
    if (strcmp(which, "unreachable") == 0) {
        int r = c ? vmp_describe(c, NULL) : err;
        vmp_close(c);
        if (r != VMP_E_UNREACHABLE && r != VMP_E_TIMEOUT) return fail("unreachable", r);
        printf("PASS unreachable %s: %s\n", transport, vmp_strerror(r));
        return 0;
    }
    if (!c) return fail("open", err);
    int rc = strcmp(which, "bad_pose") == 0   ? bad_pose(c)
             : strcmp(which, "watchdog") == 0 ? watchdog(c)
             : strcmp(which, "lapsed") == 0   ? lapsed(c)
                                              : session(c, seconds);
    vmp_close(c);
    return rc;
}
