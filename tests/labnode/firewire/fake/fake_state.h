/* The fake camera's state, for fake_dc1394.c: each simulated camera's registers (kept across
 * handles, as hardware keeps them), the open handles, and the controls and counters the tests
 * read and write (see fake_dc1394.c). Included once, by fake_dc1394.c. */
#ifndef FAKE_STATE_H
#define FAKE_STATE_H
#include <dc1394/dc1394.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

enum { MAX_CAMS = 4, F7_W = 640, F7_H = 480, F7_UNIT = 8, F7_MAX_PACKET = 4096, BUDGET = 4915, N_FEAT = 5 };
#define BASE_GUID 0x00b09d01004b3c2aULL

struct __dc1394_t { int unused; };

static const dc1394feature_t FEATS[N_FEAT] = {DC1394_FEATURE_BRIGHTNESS, DC1394_FEATURE_EXPOSURE,
    DC1394_FEATURE_WHITE_BALANCE, DC1394_FEATURE_SHUTTER, DC1394_FEATURE_GAIN};
static const char *FEAT_NAMES[N_FEAT] = {"brightness", "exposure", "white_balance", "shutter", "gain"};
static const uint32_t FEAT_MAX[N_FEAT] = {255, 1023, 1023, 4095, 1023};

typedef struct {  /* what the camera itself keeps, across handles: its registers */
    int transmission;
    dc1394video_mode_t mode; dc1394framerate_t rate; dc1394speed_t speed; dc1394operation_mode_t op;
    dc1394color_coding_t f7_coding;
    uint32_t f7_left, f7_top, f7_w, f7_h, f7_packet;
    dc1394feature_mode_t feat_mode[N_FEAT];
    uint32_t feat_value[N_FEAT], wb_ub, wb_vr;
    uint32_t allocated;  /* bandwidth units taken at capture setup */
} regs_t;

typedef struct {
    dc1394camera_t cam;  /* first member: the pointer handed out */
    int index;
    unsigned generation;
    int capturing, fd, armed;
    uint32_t n_buf, next, pending;
    uint64_t captured, t0_us, period_us;
    dc1394video_frame_t *ring;
    int *in_use, *drawn_x;
} fake_cam_t;

static pthread_mutex_t mu = PTHREAD_RECURSIVE_MUTEX_INITIALIZER_NP;  /* one lock for the whole fake */
#define LOCK pthread_mutex_lock(&mu)
#define RET(v) do { pthread_mutex_unlock(&mu); return (v); } while (0)
static regs_t regs[MAX_CAMS];
static long long c_cameras, c_stall, c_fail_at, c_drop_after, c_drop_ms, c_lag_us, c_corrupt_every, c_poison,
                 c_irm_used, c_no_context;
static long long n_served, n_dequeues, n_enqueues, n_captures, n_open, n_mode_while_streaming, last_ts, last_n;
static unsigned generation;
static uint64_t dropped_until_us;
static void (*log_handler)(dc1394log_t, const char *, void *);
static void *log_user;

static uint64_t now_us(clockid_t clk) {
    struct timespec ts;
    clock_gettime(clk, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static void reset_regs(void) {
    for (int i = 0; i < MAX_CAMS; i++) {
        regs_t *r = &regs[i];
        memset(r, 0, sizeof *r);
        r->mode = DC1394_VIDEO_MODE_640x480_YUV422; r->rate = DC1394_FRAMERATE_15; r->speed = DC1394_ISO_SPEED_400;
        r->op = DC1394_OPERATION_MODE_LEGACY; r->f7_coding = DC1394_COLOR_CODING_RAW8;
        r->f7_w = F7_W; r->f7_h = F7_H; r->f7_packet = 1152;
        for (int f = 0; f < N_FEAT; f++) { r->feat_mode[f] = DC1394_FEATURE_MODE_AUTO; r->feat_value[f] = FEAT_MAX[f] / 2; }
        r->wb_ub = r->wb_vr = 512;
    }
}

static const struct { const char *name; long long *var; long long initial; int env; } CONTROLS[] = {
    {"cameras", &c_cameras, 1, 1}, {"stall", &c_stall, 0, 1}, {"fail_dequeue_at", &c_fail_at, -1, 1},
    {"drop_after", &c_drop_after, -1, 1}, {"drop_ms", &c_drop_ms, 1000, 1}, {"lag_us", &c_lag_us, 0, 1},
    {"corrupt_every", &c_corrupt_every, 0, 1}, {"poison", &c_poison, 0, 1}, {"irm_used", &c_irm_used, 0, 1},
    {"no_context", &c_no_context, 0, 1}, {"served", &n_served, 0, 0}, {"dequeues", &n_dequeues, 0, 0},
    {"enqueues", &n_enqueues, 0, 0}, {"captures", &n_captures, 0, 0}, {"open_handles", &n_open, 0, -1},
    {"mode_while_streaming", &n_mode_while_streaming, 0, 0}, {"last_timestamp_us", &last_ts, 0, 0},
    {"last_frame", &last_n, 0, 0}};
enum { N_CONTROLS = sizeof CONTROLS / sizeof CONTROLS[0] };

static long long *control(const char *key) {
    for (int i = 0; i < N_CONTROLS; i++) if (!strcmp(key, CONTROLS[i].name)) return CONTROLS[i].var;
    return NULL;
}

static void reset_controls(void) {  /* open_handles (env -1) counts live objects: never reset */
    for (int i = 0; i < N_CONTROLS; i++) if (CONTROLS[i].env >= 0) *CONTROLS[i].var = CONTROLS[i].initial;
}

static void __attribute__((constructor)) fake_init(void) {
    reset_regs();
    reset_controls();
    for (int i = 0; i <= N_CONTROLS; i++) {
        const char *key = i < N_CONTROLS ? CONTROLS[i].name : "transmission0";
        if (i < N_CONTROLS && CONTROLS[i].env != 1) continue;
        char env[64] = "FAKE_DC1394_";
        for (size_t k = 0, n = strlen(env); key[k]; k++) env[n + k] = (char)(key[k] - (key[k] >= 'a' ? 32 : 0));
        const char *v = getenv(env);
        if (v && i == N_CONTROLS) regs[0].transmission = atoi(v);
        else if (v) *CONTROLS[i].var = atoll(v);
    }
}

int fake_dc1394_set(const char *key, long long value) {
    LOCK;
    if (!strcmp(key, "transmission0")) regs[0].transmission = (int)value;
    else if (control(key)) *control(key) = value;
    else RET(-1);
    RET(0);
}

static uint32_t irm_taken(void) {
    uint32_t sum = (uint32_t)c_irm_used;
    for (int i = 0; i < MAX_CAMS; i++) sum += regs[i].allocated;
    return sum;
}

long long fake_dc1394_get(const char *key) {
    LOCK;
    long long out = -1;
    if (!strcmp(key, "transmission0")) out = regs[0].transmission;
    else if (!strcmp(key, "irm_free")) out = BUDGET - (long long)irm_taken();
    else if (control(key)) out = *control(key);
    for (int f = 0; f < N_FEAT; f++) {
        if (!strncmp(key, "value:", 6) && !strcmp(key + 6, FEAT_NAMES[f])) out = regs[0].feat_value[f];
        if (!strncmp(key, "mode:", 5) && !strcmp(key + 5, FEAT_NAMES[f])) out = regs[0].feat_mode[f];
    }
    if (!strcmp(key, "value:wb_ub")) out = regs[0].wb_ub;
    if (!strcmp(key, "value:wb_vr")) out = regs[0].wb_vr;
    RET(out);
}

void fake_dc1394_reset(void) {  /* defaults, for the next test (open handles go stale) */
    LOCK;
    reset_regs();
    reset_controls();
    dropped_until_us = 0;
    generation++;
    pthread_mutex_unlock(&mu);
}

#endif
