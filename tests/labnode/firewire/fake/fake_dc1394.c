/* A fake libdc1394 2.2 for camnet's tests: the symbols labnode.firewire binds, with the real
 * header's prototypes and structs (<dc1394/dc1394.h> is included, so every layout is the real
 * one). Cameras serve generated frames (a grey ramp with a green marker that moves 5 px a
 * frame) in the colour coding of their mode, paced by a timerfd, so the capture's file
 * descriptor behaves like the real one: readable when a frame is ready, never otherwise.
 *
 * Controls (fake_dc1394_set / environment FAKE_DC1394_<KEY>, upper case, read at load):
 *   cameras         cameras on the bus (1); GUIDs 0x00b09d01004b3c2a + i
 *   stall           1: transmission never delivers (the fd never becomes readable)
 *   fail_dequeue_at the N-th dequeue call returns DC1394_FAILURE once
 *   drop_after      after N frames served in all, every camera vanishes for drop_ms (a bus reset /
 *                   unplug): open handles fail from then on, enumeration finds none until it is back
 *   drop_ms         (1000)
 *   lag_us          bus timestamps lie this far before the host clock (0)
 *   corrupt_every   every N-th frame is flagged corrupt (0: none)
 *   poison          1: enqueue overwrites the buffer with 0x5A (catches a caller that keeps a view)
 *   irm_used        bandwidth units other processes hold on the bus (0)
 *   no_context      1: dc1394_new() fails, as without a FireWire stack
 *   transmission0   camera 0's ISO_EN register (a crashed run leaves it on)
 * Counters (fake_dc1394_get): served, dequeues, enqueues, captures, open_handles, transmission0,
 * mode_while_streaming, last_timestamp_us, last_frame, irm_free, value:<feature>, mode:<feature>.
 */
#define _GNU_SOURCE
#include <dc1394/dc1394.h>
#include <errno.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/timerfd.h>
#include <time.h>
#include <unistd.h>

#define MAX_CAMS 4
#define BASE_GUID 0x00b09d01004b3c2aULL
#define F7_W 640
#define F7_H 480
#define F7_UNIT 8
#define F7_MAX_PACKET 4096
#define BUDGET 4915
#define MARK_W 16
#define N_FEAT 5

struct __dc1394_t { int unused; };

static const dc1394feature_t FEATS[N_FEAT] = {DC1394_FEATURE_BRIGHTNESS, DC1394_FEATURE_EXPOSURE,
    DC1394_FEATURE_WHITE_BALANCE, DC1394_FEATURE_SHUTTER, DC1394_FEATURE_GAIN};
static const char *FEAT_NAMES[N_FEAT] = {"brightness", "exposure", "white_balance", "shutter", "gain"};
static const uint32_t FEAT_MAX[N_FEAT] = {255, 1023, 1023, 4095, 1023};

typedef struct {  /* what the camera itself keeps, across handles: its registers */
    int transmission;
    dc1394video_mode_t mode;
    dc1394framerate_t rate;
    dc1394speed_t speed;
    dc1394operation_mode_t op;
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

static pthread_mutex_t mu = PTHREAD_RECURSIVE_MUTEX_INITIALIZER_NP;
static regs_t regs[MAX_CAMS];
static long long c_cameras = 1, c_stall, c_fail_at = -1, c_drop_after = -1, c_drop_ms = 1000, c_lag_us,
                 c_corrupt_every, c_poison, c_irm_used, c_no_context;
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
        r->mode = DC1394_VIDEO_MODE_640x480_YUV422;
        r->rate = DC1394_FRAMERATE_15;
        r->speed = DC1394_ISO_SPEED_400;
        r->op = DC1394_OPERATION_MODE_LEGACY;
        r->f7_coding = DC1394_COLOR_CODING_RAW8;
        r->f7_w = F7_W;
        r->f7_h = F7_H;
        r->f7_packet = 1152;
        for (int f = 0; f < N_FEAT; f++) {
            r->feat_mode[f] = DC1394_FEATURE_MODE_AUTO;
            r->feat_value[f] = FEAT_MAX[f] / 2;
        }
        r->wb_ub = r->wb_vr = 512;
    }
}

static long long *control(const char *key) {
    static const struct { const char *name; long long *var; } table[] = {
        {"cameras", &c_cameras}, {"stall", &c_stall}, {"fail_dequeue_at", &c_fail_at},
        {"drop_after", &c_drop_after}, {"drop_ms", &c_drop_ms}, {"lag_us", &c_lag_us},
        {"corrupt_every", &c_corrupt_every}, {"poison", &c_poison}, {"irm_used", &c_irm_used},
        {"no_context", &c_no_context}, {"served", &n_served}, {"dequeues", &n_dequeues},
        {"enqueues", &n_enqueues}, {"captures", &n_captures}, {"open_handles", &n_open},
        {"mode_while_streaming", &n_mode_while_streaming}, {"last_timestamp_us", &last_ts},
        {"last_frame", &last_n}};
    for (size_t i = 0; i < sizeof table / sizeof table[0]; i++)
        if (!strcmp(key, table[i].name)) return table[i].var;
    return NULL;
}

static void __attribute__((constructor)) fake_init(void) {
    reset_regs();
    const char *keys[] = {"cameras", "stall", "fail_dequeue_at", "drop_after", "drop_ms", "lag_us",
                          "corrupt_every", "poison", "irm_used", "no_context", "transmission0"};
    for (size_t i = 0; i < sizeof keys / sizeof keys[0]; i++) {
        char env[64] = "FAKE_DC1394_";
        for (const char *k = keys[i]; *k; k++) {
            char ch = *k >= 'a' && *k <= 'z' ? (char)(*k - 32) : *k;
            strncat(env, &ch, 1);
        }
        const char *v = getenv(env);
        if (!v) continue;
        if (!strcmp(keys[i], "transmission0")) regs[0].transmission = atoi(v);
        else *control(keys[i]) = atoll(v);
    }
}

int fake_dc1394_set(const char *key, long long value) {
    pthread_mutex_lock(&mu);
    int ok = 0;
    if (!strcmp(key, "transmission0")) { regs[0].transmission = (int)value; ok = 1; }
    else if (control(key)) { *control(key) = value; ok = 1; }
    pthread_mutex_unlock(&mu);
    return ok ? 0 : -1;
}

static uint32_t irm_taken(void) {
    uint32_t sum = (uint32_t)c_irm_used;
    for (int i = 0; i < MAX_CAMS; i++) sum += regs[i].allocated;
    return sum;
}

long long fake_dc1394_get(const char *key) {
    pthread_mutex_lock(&mu);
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
    pthread_mutex_unlock(&mu);
    return out;
}

void fake_dc1394_reset(void) {  /* defaults, for the next test (open handles are not touched) */
    pthread_mutex_lock(&mu);
    reset_regs();
    c_cameras = 1; c_stall = 0; c_fail_at = -1; c_drop_after = -1; c_drop_ms = 1000; c_lag_us = 0;
    c_corrupt_every = 0; c_poison = 0; c_irm_used = 0; c_no_context = 0;
    n_served = n_dequeues = n_enqueues = n_captures = n_mode_while_streaming = last_ts = last_n = 0;
    dropped_until_us = 0;
    generation++;
    pthread_mutex_unlock(&mu);
}

/* The marker's left column in frame n, and its centre as the node should measure it. */
static int marker_x(uint64_t n, uint32_t w) { return 40 + (int)((n * 5) % (w > 96 ? w - 96 : 1)); }
double fake_dc1394_target_center(unsigned long long n, unsigned w) { return marker_x(n, w) + (MARK_W - 1) / 2.0; }

static int dropped_now(void) { return now_us(CLOCK_MONOTONIC) < dropped_until_us; }

static void say(const char *msg) {
    if (log_handler) log_handler(DC1394_LOG_ERROR, msg, log_user);
}

/* ------------------------------------------------------------------ modes */

static int mode_info(const regs_t *r, dc1394video_mode_t mode, uint32_t *w, uint32_t *h, dc1394color_coding_t *c) {
    switch (mode) {
    case DC1394_VIDEO_MODE_640x480_YUV422: *w = 640; *h = 480; *c = DC1394_COLOR_CODING_YUV422; return 1;
    case DC1394_VIDEO_MODE_640x480_RGB8: *w = 640; *h = 480; *c = DC1394_COLOR_CODING_RGB8; return 1;
    case DC1394_VIDEO_MODE_640x480_MONO8: *w = 640; *h = 480; *c = DC1394_COLOR_CODING_MONO8; return 1;
    case DC1394_VIDEO_MODE_FORMAT7_0: *w = r->f7_w; *h = r->f7_h; *c = r->f7_coding; return 1;
    default: return 0;
    }
}

static uint32_t bytes_pp(dc1394color_coding_t c) {
    return c == DC1394_COLOR_CODING_RGB8 ? 3 : c == DC1394_COLOR_CODING_YUV422 ? 2 : 1;
}

static uint32_t packets_per_frame(const regs_t *r) {
    uint64_t bytes = (uint64_t)r->f7_w * r->f7_h * bytes_pp(r->f7_coding);
    return (uint32_t)((bytes + r->f7_packet - 1) / r->f7_packet);
}

static double rate_fps(dc1394framerate_t rate) { return 1.875 * (double)(1 << (rate - DC1394_FRAMERATE_1_875)); }

static fake_cam_t *fc(dc1394camera_t *camera) { return (fake_cam_t *)camera; }

static int stale(dc1394camera_t *camera) { return fc(camera)->generation != generation || dropped_now(); }

/* ------------------------------------------------------------------ system and cameras */

dc1394_t *dc1394_new(void) { return c_no_context ? NULL : calloc(1, sizeof(dc1394_t)); }
void dc1394_free(dc1394_t *d) { free(d); }

dc1394error_t dc1394_camera_enumerate(dc1394_t *d, dc1394camera_list_t **list) {
    (void)d;
    pthread_mutex_lock(&mu);
    int n = dropped_now() ? 0 : (int)(c_cameras < MAX_CAMS ? c_cameras : MAX_CAMS);
    *list = calloc(1, sizeof **list);
    (*list)->num = (uint32_t)n;
    (*list)->ids = n ? calloc((size_t)n, sizeof(dc1394camera_id_t)) : NULL;
    for (int i = 0; i < n; i++) {
        (*list)->ids[i].guid = BASE_GUID + (uint64_t)i;
        (*list)->ids[i].unit = 0;
    }
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

void dc1394_camera_free_list(dc1394camera_list_t *list) {
    if (list) free(list->ids);
    free(list);
}

dc1394camera_t *dc1394_camera_new_unit(dc1394_t *d, uint64_t guid, int unit) {
    (void)d;
    pthread_mutex_lock(&mu);
    long long index = (long long)(guid - BASE_GUID);
    fake_cam_t *f = NULL;
    if (!dropped_now() && index >= 0 && index < c_cameras && index < MAX_CAMS && unit <= 0) {
        f = calloc(1, sizeof *f);
        f->cam.guid = guid;
        f->cam.unit = 0;
        f->cam.vendor = "camnet";
        f->cam.model = "fake IIDC camera";
        f->cam.vendor_id = 0x00b09d;
        f->cam.model_id = 0x000001;
        f->cam.iidc_version = DC1394_IIDC_VERSION_1_31;
        f->cam.bmode_capable = DC1394_TRUE;
        f->index = (int)index;
        f->generation = generation;
        f->fd = -1;
        n_open++;
    }
    pthread_mutex_unlock(&mu);
    return f ? &f->cam : NULL;
}

dc1394error_t dc1394_capture_stop(dc1394camera_t *camera);

void dc1394_camera_free(dc1394camera_t *camera) {
    if (!camera) return;
    pthread_mutex_lock(&mu);
    dc1394_capture_stop(camera);
    n_open--;
    free(fc(camera));
    pthread_mutex_unlock(&mu);
}

/* ------------------------------------------------------------------ video settings */

#define REGS(camera) (&regs[fc(camera)->index])
#define GUARD(camera) do { if (stale(camera)) { pthread_mutex_unlock(&mu); return DC1394_FAILURE; } } while (0)

dc1394error_t dc1394_video_get_supported_modes(dc1394camera_t *camera, dc1394video_modes_t *modes) {
    (void)camera;
    modes->num = 4;
    modes->modes[0] = DC1394_VIDEO_MODE_640x480_YUV422;
    modes->modes[1] = DC1394_VIDEO_MODE_640x480_RGB8;
    modes->modes[2] = DC1394_VIDEO_MODE_640x480_MONO8;
    modes->modes[3] = DC1394_VIDEO_MODE_FORMAT7_0;
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_video_get_supported_framerates(dc1394camera_t *camera, dc1394video_mode_t mode,
                                                    dc1394framerates_t *rates) {
    (void)camera;
    if (mode == DC1394_VIDEO_MODE_FORMAT7_0) return DC1394_INVALID_VIDEO_MODE;
    rates->num = 3;
    rates->framerates[0] = DC1394_FRAMERATE_7_5;
    rates->framerates[1] = DC1394_FRAMERATE_15;
    rates->framerates[2] = DC1394_FRAMERATE_30;
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_video_set_mode(dc1394camera_t *camera, dc1394video_mode_t mode) {
    uint32_t w, h;
    dc1394color_coding_t c = DC1394_COLOR_CODING_MONO8;
    pthread_mutex_lock(&mu);
    GUARD(camera);
    regs_t *r = REGS(camera);
    dc1394error_t err = DC1394_INVALID_VIDEO_MODE;
    if (mode_info(r, mode, &w, &h, &c)) {
        n_mode_while_streaming += r->transmission;
        r->mode = mode;
        err = DC1394_SUCCESS;
    }
    pthread_mutex_unlock(&mu);
    return err;
}

dc1394error_t dc1394_video_set_framerate(dc1394camera_t *camera, dc1394framerate_t rate) {
    pthread_mutex_lock(&mu);
    GUARD(camera);
    dc1394error_t err = DC1394_INVALID_FRAMERATE;
    if (rate >= DC1394_FRAMERATE_7_5 && rate <= DC1394_FRAMERATE_30) {
        n_mode_while_streaming += REGS(camera)->transmission;
        REGS(camera)->rate = rate;
        err = DC1394_SUCCESS;
    }
    pthread_mutex_unlock(&mu);
    return err;
}

dc1394error_t dc1394_video_set_operation_mode(dc1394camera_t *camera, dc1394operation_mode_t mode) {
    if (mode != DC1394_OPERATION_MODE_LEGACY && mode != DC1394_OPERATION_MODE_1394B)
        return DC1394_INVALID_OPERATION_MODE;
    pthread_mutex_lock(&mu);
    GUARD(camera);
    REGS(camera)->op = mode;
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_video_set_iso_speed(dc1394camera_t *camera, dc1394speed_t speed) {
    pthread_mutex_lock(&mu);
    GUARD(camera);
    regs_t *r = REGS(camera);
    dc1394error_t err = DC1394_SUCCESS;
    if (speed > DC1394_ISO_SPEED_3200 || (speed > DC1394_ISO_SPEED_400 && r->op != DC1394_OPERATION_MODE_1394B))
        err = DC1394_INVALID_ISO_SPEED;  /* legacy (1394a) stops at S400, as the real library checks */
    else
        r->speed = speed;
    pthread_mutex_unlock(&mu);
    return err;
}

dc1394error_t dc1394_video_get_transmission(dc1394camera_t *camera, dc1394switch_t *pwr) {
    pthread_mutex_lock(&mu);
    GUARD(camera);
    *pwr = REGS(camera)->transmission ? DC1394_ON : DC1394_OFF;
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

/* Quadlets per packet as the real library computes them: for the fixed VGA modes IIDC sends one
 * line per packet at 15 fps (YUV422 320, RGB8 480, MONO8 160 quadlets), scaling with the rate;
 * Format7 sends packet_size bytes. Plus 3 quadlets of header; units are S1600 quadlet times. */
dc1394error_t dc1394_video_get_bandwidth_usage(dc1394camera_t *camera, uint32_t *bandwidth) {
    uint32_t w = 0, h = 0, qpp;
    dc1394color_coding_t c = DC1394_COLOR_CODING_MONO8;
    pthread_mutex_lock(&mu);
    GUARD(camera);
    regs_t *r = REGS(camera);
    mode_info(r, r->mode, &w, &h, &c);
    if (r->mode == DC1394_VIDEO_MODE_FORMAT7_0)
        qpp = r->f7_packet / 4;
    else
        qpp = (uint32_t)(w * bytes_pp(c) * rate_fps(r->rate) / 15.0 / 4.0);
    qpp += 3;
    *bandwidth = r->speed >= DC1394_ISO_SPEED_1600 ? qpp >> (r->speed - DC1394_ISO_SPEED_1600)
                                                   : qpp << (DC1394_ISO_SPEED_1600 - r->speed);
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

/* ------------------------------------------------------------------ Format7 (mode 0 only) */

dc1394error_t dc1394_format7_get_max_image_size(dc1394camera_t *camera, dc1394video_mode_t mode, uint32_t *w,
                                                uint32_t *h) {
    (void)camera;
    if (mode != DC1394_VIDEO_MODE_FORMAT7_0) return DC1394_INVALID_VIDEO_MODE;
    *w = F7_W;
    *h = F7_H;
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_format7_get_color_codings(dc1394camera_t *camera, dc1394video_mode_t mode,
                                               dc1394color_codings_t *codings) {
    (void)camera;
    if (mode != DC1394_VIDEO_MODE_FORMAT7_0) return DC1394_INVALID_VIDEO_MODE;
    codings->num = 5;
    codings->codings[0] = DC1394_COLOR_CODING_MONO8;
    codings->codings[1] = DC1394_COLOR_CODING_RAW8;
    codings->codings[2] = DC1394_COLOR_CODING_YUV422;
    codings->codings[3] = DC1394_COLOR_CODING_RGB8;
    codings->codings[4] = DC1394_COLOR_CODING_MONO16;
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_format7_set_roi(dc1394camera_t *camera, dc1394video_mode_t mode, dc1394color_coding_t coding,
                                     int32_t packet_size, int32_t left, int32_t top, int32_t width, int32_t height) {
    pthread_mutex_lock(&mu);
    GUARD(camera);
    regs_t *r = REGS(camera);
    dc1394error_t err = DC1394_SUCCESS;
    if (mode != DC1394_VIDEO_MODE_FORMAT7_0) err = DC1394_INVALID_VIDEO_MODE;
    else if (left < 0 || top < 0 || width <= 0 || height <= 0 || left + width > F7_W || top + height > F7_H ||
             width % F7_UNIT || height % F7_UNIT || left % F7_UNIT || top % F7_UNIT)
        err = DC1394_INVALID_ARGUMENT_VALUE;
    else if ((int)coding != DC1394_QUERY_FROM_CAMERA &&
             (coding < DC1394_COLOR_CODING_MONO8 || coding > DC1394_COLOR_CODING_RAW16))
        err = DC1394_INVALID_COLOR_CODING;
    else if (packet_size > F7_MAX_PACKET || (packet_size > 0 && packet_size % F7_UNIT) ||
             (packet_size <= 0 && packet_size != DC1394_USE_RECOMMENDED && packet_size != DC1394_USE_MAX_AVAIL &&
              packet_size != DC1394_QUERY_FROM_CAMERA))
        err = DC1394_INVALID_ARGUMENT_VALUE;
    if (err == DC1394_SUCCESS) {
        n_mode_while_streaming += r->transmission;
        if ((int)coding != DC1394_QUERY_FROM_CAMERA) r->f7_coding = coding;
        r->f7_left = (uint32_t)left; r->f7_top = (uint32_t)top;
        r->f7_w = (uint32_t)width; r->f7_h = (uint32_t)height;
        if (packet_size == DC1394_USE_MAX_AVAIL) r->f7_packet = F7_MAX_PACKET;
        else if (packet_size == DC1394_USE_RECOMMENDED) {  /* about 30 fps */
            uint64_t want = (uint64_t)r->f7_w * r->f7_h * bytes_pp(r->f7_coding) * 30 / 8000;
            want = (want + F7_UNIT - 1) / F7_UNIT * F7_UNIT;
            r->f7_packet = (uint32_t)(want > F7_MAX_PACKET ? F7_MAX_PACKET : want < F7_UNIT ? F7_UNIT : want);
        } else if (packet_size > 0) r->f7_packet = (uint32_t)packet_size;
    }
    pthread_mutex_unlock(&mu);
    return err;
}

dc1394error_t dc1394_format7_get_roi(dc1394camera_t *camera, dc1394video_mode_t mode, dc1394color_coding_t *coding,
                                     uint32_t *packet_size, uint32_t *left, uint32_t *top, uint32_t *width,
                                     uint32_t *height) {
    if (mode != DC1394_VIDEO_MODE_FORMAT7_0) return DC1394_INVALID_VIDEO_MODE;
    pthread_mutex_lock(&mu);
    regs_t *r = REGS(camera);
    *coding = r->f7_coding; *packet_size = r->f7_packet; *left = r->f7_left; *top = r->f7_top;
    *width = r->f7_w; *height = r->f7_h;
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_format7_get_packets_per_frame(dc1394camera_t *camera, dc1394video_mode_t mode, uint32_t *ppf) {
    if (mode != DC1394_VIDEO_MODE_FORMAT7_0) return DC1394_INVALID_VIDEO_MODE;
    pthread_mutex_lock(&mu);
    *ppf = packets_per_frame(REGS(camera));
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

/* ------------------------------------------------------------------ features */

static int feat_index(dc1394feature_t feature) {
    for (int f = 0; f < N_FEAT; f++)
        if (FEATS[f] == feature) return f;
    return -1;
}

dc1394error_t dc1394_feature_is_present(dc1394camera_t *camera, dc1394feature_t feature, dc1394bool_t *value) {
    (void)camera;
    *value = feat_index(feature) >= 0 ? DC1394_TRUE : DC1394_FALSE;
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_feature_get_boundaries(dc1394camera_t *camera, dc1394feature_t feature, uint32_t *min,
                                            uint32_t *max) {
    (void)camera;
    int f = feat_index(feature);
    if (f < 0) return DC1394_INVALID_FEATURE;
    *min = feature == DC1394_FEATURE_SHUTTER ? 1 : 0;
    *max = FEAT_MAX[f];
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_feature_get_mode(dc1394camera_t *camera, dc1394feature_t feature, dc1394feature_mode_t *mode) {
    int f = feat_index(feature);
    if (f < 0) return DC1394_INVALID_FEATURE;
    pthread_mutex_lock(&mu);
    *mode = REGS(camera)->feat_mode[f];
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_feature_set_mode(dc1394camera_t *camera, dc1394feature_t feature, dc1394feature_mode_t mode) {
    int f = feat_index(feature);
    if (f < 0) return DC1394_INVALID_FEATURE;
    if (mode < DC1394_FEATURE_MODE_MANUAL || mode > DC1394_FEATURE_MODE_ONE_PUSH_AUTO) return DC1394_INVALID_FEATURE_MODE;
    pthread_mutex_lock(&mu);
    REGS(camera)->feat_mode[f] = mode;
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_feature_set_value(dc1394camera_t *camera, dc1394feature_t feature, uint32_t value) {
    int f = feat_index(feature);
    if (f < 0 || feature == DC1394_FEATURE_WHITE_BALANCE) return DC1394_INVALID_FEATURE;
    if (value > FEAT_MAX[f]) return DC1394_REQ_VALUE_OUTSIDE_RANGE;
    pthread_mutex_lock(&mu);
    REGS(camera)->feat_value[f] = value;
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_feature_whitebalance_set_value(dc1394camera_t *camera, uint32_t u_b, uint32_t v_r) {
    if (u_b > 1023 || v_r > 1023) return DC1394_REQ_VALUE_OUTSIDE_RANGE;
    pthread_mutex_lock(&mu);
    REGS(camera)->wb_ub = u_b;
    REGS(camera)->wb_vr = v_r;
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

/* ------------------------------------------------------------------ capture */

static void arm(fake_cam_t *f, int on) {
    struct itimerspec spec;
    memset(&spec, 0, sizeof spec);
    if (on && !c_stall) {
        spec.it_interval.tv_sec = (time_t)(f->period_us / 1000000u);
        spec.it_interval.tv_nsec = (long)(f->period_us % 1000000u) * 1000;
        spec.it_value = spec.it_interval;
        f->t0_us = now_us(CLOCK_REALTIME) - (uint64_t)c_lag_us;
        f->captured = 0;
        f->pending = 0;
    }
    timerfd_settime(f->fd, 0, &spec, NULL);
    f->armed = on && !c_stall;
}

dc1394error_t dc1394_video_set_transmission(dc1394camera_t *camera, dc1394switch_t pwr) {
    pthread_mutex_lock(&mu);
    GUARD(camera);
    fake_cam_t *f = fc(camera);
    REGS(camera)->transmission = pwr == DC1394_ON;
    if (f->capturing) arm(f, pwr == DC1394_ON);
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_capture_setup(dc1394camera_t *camera, uint32_t num_dma_buffers, uint32_t flags) {
    uint32_t w = 0, h = 0, units = 0;
    dc1394color_coding_t c = DC1394_COLOR_CODING_MONO8;
    pthread_mutex_lock(&mu);
    GUARD(camera);
    fake_cam_t *f = fc(camera);
    regs_t *r = REGS(camera);
    if (f->capturing) { pthread_mutex_unlock(&mu); return DC1394_CAPTURE_IS_RUNNING; }
    dc1394_video_get_bandwidth_usage(camera, &units);
    if ((flags & (DC1394_CAPTURE_FLAGS_DEFAULT | DC1394_CAPTURE_FLAGS_BANDWIDTH_ALLOC)) && irm_taken() + units > BUDGET) {
        pthread_mutex_unlock(&mu);
        say("fake: not enough isochronous bandwidth left");
        return DC1394_NO_BANDWIDTH;
    }
    r->allocated = units;
    mode_info(r, r->mode, &w, &h, &c);
    f->n_buf = num_dma_buffers < 1 ? 1 : num_dma_buffers;
    f->ring = calloc(f->n_buf, sizeof *f->ring);
    f->in_use = calloc(f->n_buf, sizeof(int));
    f->drawn_x = calloc(f->n_buf, sizeof(int));
    uint32_t stride = w * bytes_pp(c);
    for (uint32_t i = 0; i < f->n_buf; i++) {
        dc1394video_frame_t *fr = &f->ring[i];
        fr->image = calloc(1, (size_t)stride * h);
        fr->size[0] = w; fr->size[1] = h;
        fr->position[0] = r->mode == DC1394_VIDEO_MODE_FORMAT7_0 ? r->f7_left : 0;
        fr->position[1] = r->mode == DC1394_VIDEO_MODE_FORMAT7_0 ? r->f7_top : 0;
        fr->color_coding = c;
        fr->color_filter = DC1394_COLOR_FILTER_RGGB;
        fr->yuv_byte_order = DC1394_BYTE_ORDER_UYVY;
        fr->data_depth = 8;
        fr->stride = stride;
        fr->video_mode = r->mode;
        fr->total_bytes = fr->allocated_image_bytes = (uint64_t)stride * h;
        fr->image_bytes = stride * h;
        fr->camera = camera;
        fr->id = i;
        f->drawn_x[i] = -1;
    }
    f->period_us = r->mode == DC1394_VIDEO_MODE_FORMAT7_0 ? (uint64_t)packets_per_frame(r) * 125u
                                                         : (uint64_t)(1e6 / rate_fps(r->rate));
    f->fd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
    f->capturing = 1;
    f->next = 0;
    n_captures++;
    if (r->transmission) arm(f, 1);
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_capture_stop(dc1394camera_t *camera) {
    pthread_mutex_lock(&mu);
    fake_cam_t *f = fc(camera);
    if (!f->capturing) { pthread_mutex_unlock(&mu); return DC1394_CAPTURE_IS_NOT_SET; }
    close(f->fd);
    f->fd = -1;
    for (uint32_t i = 0; i < f->n_buf; i++) free(f->ring[i].image);
    free(f->ring); free(f->in_use); free(f->drawn_x);
    f->ring = NULL;
    f->capturing = 0;
    if (f->generation == generation) REGS(camera)->allocated = 0;
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

int dc1394_capture_get_fileno(dc1394camera_t *camera) { return fc(camera)->fd; }

/* The scene of frame n at (x, y): a grey ramp, and the green marker over the middle half. */
static void scene(uint64_t n, uint32_t x, uint32_t y, uint32_t w, uint32_t h, uint8_t rgb[3]) {
    int mx = marker_x(n, w);
    if ((int)x >= mx && (int)x < mx + MARK_W && y >= h / 4 && y < 3 * h / 4) {
        rgb[0] = 0; rgb[1] = 200; rgb[2] = 0;
        return;
    }
    uint8_t v = (uint8_t)(60 + 100 * x / w + (y * 8 / h));
    rgb[0] = rgb[1] = rgb[2] = v;
}

static uint8_t clamp8(double v) { return (uint8_t)(v < 0 ? 0 : v > 255 ? 255 : v + 0.5); }

/* Columns [x0, x1) of frame n into buf, in the frame's coding (YUV as JFIF full range, as IIDC). */
static void render(dc1394video_frame_t *fr, uint64_t n, uint32_t x0, uint32_t x1) {
    uint32_t w = fr->size[0], h = fr->size[1];
    uint8_t a[3], b[3];
    x0 &= ~1u;
    if (x1 > w) x1 = w;
    for (uint32_t y = 0; y < h; y++) {
        uint8_t *row = fr->image + (size_t)y * fr->stride;
        for (uint32_t x = x0; x < x1; x += 2) {
            scene(n, x, y, w, h, a);
            scene(n, x + 1, y, w, h, b);
            switch (fr->color_coding) {
            case DC1394_COLOR_CODING_RGB8:
                memcpy(row + 3 * x, a, 3); memcpy(row + 3 * x + 3, b, 3); break;
            case DC1394_COLOR_CODING_MONO8:
                row[x] = clamp8(0.299 * a[0] + 0.587 * a[1] + 0.114 * a[2]);
                row[x + 1] = clamp8(0.299 * b[0] + 0.587 * b[1] + 0.114 * b[2]); break;
            case DC1394_COLOR_CODING_RAW8:  /* RGGB tile */
                row[x] = (y & 1) ? a[1] : a[0];
                row[x + 1] = (y & 1) ? b[2] : b[1]; break;
            default: {  /* YUV422, UYVY */
                double r = (a[0] + b[0]) / 2.0, g = (a[1] + b[1]) / 2.0, bl = (a[2] + b[2]) / 2.0;
                row[2 * x] = clamp8(128 - 0.168736 * r - 0.331264 * g + 0.5 * bl);
                row[2 * x + 1] = clamp8(0.299 * a[0] + 0.587 * a[1] + 0.114 * a[2]);
                row[2 * x + 2] = clamp8(128 + 0.5 * r - 0.418688 * g - 0.081312 * bl);
                row[2 * x + 3] = clamp8(0.299 * b[0] + 0.587 * b[1] + 0.114 * b[2]);
            }
            }
        }
    }
}

static void draw(fake_cam_t *f, uint32_t slot, uint64_t n) {
    dc1394video_frame_t *fr = &f->ring[slot];
    int old = f->drawn_x[slot], mx = marker_x(n, fr->size[0]);
    if (old < 0) render(fr, n, 0, fr->size[0]);
    else if (old != mx) {  /* only the marker moved: redraw its old and new columns */
        render(fr, n, (uint32_t)old, (uint32_t)old + MARK_W + 2);
        render(fr, n, (uint32_t)mx, (uint32_t)mx + MARK_W + 2);
    }
    f->drawn_x[slot] = mx;
}

static void take_expirations(fake_cam_t *f) {
    uint64_t k = 0;
    if (read(f->fd, &k, sizeof k) != (ssize_t)sizeof k) k = 0;
    f->captured += k;
    f->pending += (uint32_t)k;
    if (f->pending > f->n_buf) f->pending = f->n_buf;  /* the DMA ring overflowed: the oldest are lost */
}

dc1394error_t dc1394_capture_dequeue(dc1394camera_t *camera, dc1394capture_policy_t policy,
                                     dc1394video_frame_t **frame) {
    pthread_mutex_lock(&mu);
    fake_cam_t *f = fc(camera);
    *frame = NULL;
    n_dequeues++;
    dc1394error_t err = DC1394_SUCCESS;
    if (!f->capturing) err = DC1394_CAPTURE_IS_NOT_SET;
    else if (policy != DC1394_CAPTURE_POLICY_POLL && policy != DC1394_CAPTURE_POLICY_WAIT) err = DC1394_INVALID_CAPTURE_POLICY;
    else if (stale(camera) || n_dequeues == c_fail_at) { say("fake: dequeue failed"); err = DC1394_FAILURE; }
    if (err != DC1394_SUCCESS || !f->armed) { pthread_mutex_unlock(&mu); return err; }
    take_expirations(f);
    uint32_t slot = f->next;
    if (f->pending == 0 || f->in_use[slot]) { pthread_mutex_unlock(&mu); return DC1394_SUCCESS; }
    uint64_t n = f->captured - f->pending;
    f->pending--;
    f->next = (slot + 1) % f->n_buf;
    dc1394video_frame_t *fr = &f->ring[slot];
    draw(f, slot, n);
    fr->timestamp = f->t0_us + n * f->period_us;  /* start of frame n on the bus clock */
    fr->frames_behind = f->pending;
    f->in_use[slot] = 1;
    *frame = fr;
    if (f->pending) {  /* frames left in the ring: the descriptor stays readable */
        struct itimerspec spec = {{0, 0}, {0, 1}};
        spec.it_interval.tv_sec = (time_t)(f->period_us / 1000000u);
        spec.it_interval.tv_nsec = (long)(f->period_us % 1000000u) * 1000;
        f->pending--;  /* the immediate expiry adds it back */
        f->captured--;
        timerfd_settime(f->fd, 0, &spec, NULL);
    }
    last_ts = (long long)fr->timestamp;
    last_n = (long long)n;
    if (++n_served == c_drop_after) {  /* unplugged: every handle goes stale, the bus forgets its allocations */
        dropped_until_us = now_us(CLOCK_MONOTONIC) + (uint64_t)c_drop_ms * 1000u;
        generation++;
        for (int i = 0; i < MAX_CAMS; i++) regs[i].allocated = 0;
    }
    pthread_mutex_unlock(&mu);
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_capture_enqueue(dc1394camera_t *camera, dc1394video_frame_t *frame) {
    pthread_mutex_lock(&mu);
    fake_cam_t *f = fc(camera);
    dc1394error_t err = DC1394_SUCCESS;
    if (!f->capturing || frame < f->ring || frame >= f->ring + f->n_buf || !f->in_use[frame->id])
        err = DC1394_INVALID_ARGUMENT_VALUE;
    else {
        f->in_use[frame->id] = 0;
        n_enqueues++;
        if (c_poison) {
            memset(frame->image, 0x5A, frame->image_bytes);
            f->drawn_x[frame->id] = -1;
        }
    }
    pthread_mutex_unlock(&mu);
    return err;
}

dc1394bool_t dc1394_capture_is_frame_corrupt(dc1394camera_t *camera, dc1394video_frame_t *frame) {
    (void)camera;
    uint64_t n = (frame->timestamp - fc(camera)->t0_us) / (fc(camera)->period_us ? fc(camera)->period_us : 1);
    return c_corrupt_every > 0 && n % (uint64_t)c_corrupt_every == (uint64_t)c_corrupt_every - 1;
}

/* ------------------------------------------------------------------ errors and log */

const char *dc1394_error_get_string(dc1394error_t error) {
    static const char *text[] = {"Success", "Generic failure", "This node is not a camera",
        "Function not supported by this camera", "Camera not initialized", "Memory allocation failure",
        "Tagged register not found", "Could not allocate an ISO channel", "Could not allocate bandwidth",
        "IOCTL failure", "Capture is not set", "Capture is running", "RAW1394 failure",
        "Format_7 Error_flag_1 is set", "Format_7 Error_flag_2 is set", "Invalid argument value",
        "Requested value is out of range", "Invalid feature", "Invalid video format", "Invalid video mode",
        "Invalid framerate", "Invalid trigger mode", "Invalid trigger source", "Invalid ISO speed",
        "Invalid IIDC version", "Invalid Format_7 color coding", "Invalid Format_7 elementary Bayer tile",
        "Invalid capture mode", "Invalid error code", "Invalid Bayer method", "Invalid video1394 device",
        "Invalid operation mode", "Invalid trigger polarity", "Invalid feature mode", "Invalid log type",
        "Invalid byte order", "Invalid stereo method", "Basler error: no more SFF chunks",
        "Basler error: corrupted SFF chunk", "Basler error: unknown SFF chunk"};
    int i = -(int)error;
    return i >= 0 && i < (int)(sizeof text / sizeof text[0]) ? text[i] : "Invalid error code";
}

dc1394error_t dc1394_log_register_handler(dc1394log_t type, void (*handler)(dc1394log_t, const char *, void *),
                                          void *user) {
    if (type == DC1394_LOG_ERROR) {
        log_handler = handler;
        log_user = user;
    }
    return DC1394_SUCCESS;
}
