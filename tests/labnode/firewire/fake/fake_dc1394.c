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
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/timerfd.h>
#include <time.h>
#include <unistd.h>

#include "fake_scene.h"
#include "fake_state.h"

/* The marker's centre in frame n, as the node should measure it. */
double fake_dc1394_target_center(unsigned long long n, unsigned w) { return marker_x(n, w) + (MARK_W - 1) / 2.0; }

static int dropped_now(void) { return now_us(CLOCK_MONOTONIC) < dropped_until_us; }

static void say(const char *msg) {
    if (log_handler) log_handler(DC1394_LOG_ERROR, msg, log_user);
}

/* ------------------------------------------------------------------ modes */

static const dc1394video_mode_t MODES[4] = {DC1394_VIDEO_MODE_640x480_YUV422, DC1394_VIDEO_MODE_640x480_RGB8,
    DC1394_VIDEO_MODE_640x480_MONO8, DC1394_VIDEO_MODE_FORMAT7_0};
static const dc1394color_coding_t MODE_CODINGS[3] = {DC1394_COLOR_CODING_YUV422, DC1394_COLOR_CODING_RGB8,
    DC1394_COLOR_CODING_MONO8};

static int mode_info(const regs_t *r, dc1394video_mode_t mode, uint32_t *w, uint32_t *h, dc1394color_coding_t *c) {
    if (mode == DC1394_VIDEO_MODE_FORMAT7_0) { *w = r->f7_w; *h = r->f7_h; *c = r->f7_coding; return 1; }
    for (int i = 0; i < 3; i++)
        if (mode == MODES[i]) { *w = 640; *h = 480; *c = MODE_CODINGS[i]; return 1; }
    return 0;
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
    LOCK;
    int n = dropped_now() ? 0 : (int)(c_cameras < MAX_CAMS ? c_cameras : MAX_CAMS);
    *list = calloc(1, sizeof **list);
    (*list)->num = (uint32_t)n;
    (*list)->ids = n ? calloc((size_t)n, sizeof(dc1394camera_id_t)) : NULL;
    for (int i = 0; i < n; i++) (*list)->ids[i].guid = BASE_GUID + (uint64_t)i;  /* unit 0 (calloc) */
    RET(DC1394_SUCCESS);
}

void dc1394_camera_free_list(dc1394camera_list_t *list) {
    if (list) free(list->ids);
    free(list);
}

dc1394camera_t *dc1394_camera_new_unit(dc1394_t *d, uint64_t guid, int unit) {
    (void)d;
    LOCK;
    long long index = (long long)(guid - BASE_GUID);
    if (dropped_now() || index < 0 || index >= c_cameras || index >= MAX_CAMS || unit > 0) RET(NULL);
    fake_cam_t *f = calloc(1, sizeof *f);
    f->cam.guid = guid; f->cam.vendor = "camnet"; f->cam.model = "fake IIDC camera";
    f->cam.vendor_id = 0x00b09d; f->cam.model_id = 0x000001;
    f->cam.iidc_version = DC1394_IIDC_VERSION_1_31; f->cam.bmode_capable = DC1394_TRUE;
    f->index = (int)index; f->generation = generation; f->fd = -1;
    n_open++;
    RET(&f->cam);
}

dc1394error_t dc1394_capture_stop(dc1394camera_t *camera);

void dc1394_camera_free(dc1394camera_t *camera) {
    if (!camera) return;
    LOCK;
    dc1394_capture_stop(camera);
    n_open--;
    free(fc(camera));
    pthread_mutex_unlock(&mu);
}

/* ------------------------------------------------------------------ video settings */

#define REGS(camera) (&regs[fc(camera)->index])
#define GUARD(camera) do { LOCK; if (stale(camera)) RET(DC1394_FAILURE); } while (0)  /* locks */

dc1394error_t dc1394_video_get_supported_modes(dc1394camera_t *camera, dc1394video_modes_t *modes) {
    (void)camera;
    modes->num = 4;
    memcpy(modes->modes, MODES, sizeof MODES);
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_video_get_supported_framerates(dc1394camera_t *camera, dc1394video_mode_t mode,
                                                    dc1394framerates_t *rates) {
    (void)camera;
    if (mode == DC1394_VIDEO_MODE_FORMAT7_0) return DC1394_INVALID_VIDEO_MODE;
    rates->num = 3;
    for (int i = 0; i < 3; i++) rates->framerates[i] = DC1394_FRAMERATE_7_5 + i;
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_video_set_mode(dc1394camera_t *camera, dc1394video_mode_t mode) {
    uint32_t w, h;
    dc1394color_coding_t c = DC1394_COLOR_CODING_MONO8;
    GUARD(camera);
    regs_t *r = REGS(camera);
    if (!mode_info(r, mode, &w, &h, &c)) RET(DC1394_INVALID_VIDEO_MODE);
    n_mode_while_streaming += r->transmission;
    r->mode = mode;
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_video_set_framerate(dc1394camera_t *camera, dc1394framerate_t rate) {
    GUARD(camera);
    if (rate < DC1394_FRAMERATE_7_5 || rate > DC1394_FRAMERATE_30) RET(DC1394_INVALID_FRAMERATE);
    n_mode_while_streaming += REGS(camera)->transmission;
    REGS(camera)->rate = rate;
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_video_set_operation_mode(dc1394camera_t *camera, dc1394operation_mode_t mode) {
    if (mode != DC1394_OPERATION_MODE_LEGACY && mode != DC1394_OPERATION_MODE_1394B)
        return DC1394_INVALID_OPERATION_MODE;
    GUARD(camera);
    REGS(camera)->op = mode;
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_video_set_iso_speed(dc1394camera_t *camera, dc1394speed_t speed) {
    GUARD(camera);
    regs_t *r = REGS(camera);  /* legacy (1394a) stops at S400, as the real library checks */
    if (speed > DC1394_ISO_SPEED_3200 || (speed > DC1394_ISO_SPEED_400 && r->op != DC1394_OPERATION_MODE_1394B))
        RET(DC1394_INVALID_ISO_SPEED);
    r->speed = speed;
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_video_get_transmission(dc1394camera_t *camera, dc1394switch_t *pwr) {
    GUARD(camera);
    *pwr = REGS(camera)->transmission ? DC1394_ON : DC1394_OFF;
    RET(DC1394_SUCCESS);
}

/* Quadlets per packet as the real library computes them: for the fixed VGA modes IIDC sends one
 * line per packet at 15 fps (YUV422 320, RGB8 480, MONO8 160 quadlets), scaling with the rate;
 * Format7 sends packet_size bytes. Plus 3 quadlets of header; units are S1600 quadlet times. */
dc1394error_t dc1394_video_get_bandwidth_usage(dc1394camera_t *camera, uint32_t *bandwidth) {
    uint32_t w = 0, h = 0, qpp;
    dc1394color_coding_t c = DC1394_COLOR_CODING_MONO8;
    GUARD(camera);
    regs_t *r = REGS(camera);
    mode_info(r, r->mode, &w, &h, &c);
    qpp = 3 + (r->mode == DC1394_VIDEO_MODE_FORMAT7_0 ? r->f7_packet / 4
                                                      : (uint32_t)(w * bytes_pp(c) * rate_fps(r->rate) / 15.0 / 4.0));
    *bandwidth = r->speed >= DC1394_ISO_SPEED_1600 ? qpp >> (r->speed - DC1394_ISO_SPEED_1600)
                                                   : qpp << (DC1394_ISO_SPEED_1600 - r->speed);
    RET(DC1394_SUCCESS);
}

/* ------------------------------------------------------------------ Format7 (mode 0 only) */

dc1394error_t dc1394_format7_get_max_image_size(dc1394camera_t *camera, dc1394video_mode_t mode, uint32_t *w,
                                                uint32_t *h) {
    (void)camera;
    if (mode != DC1394_VIDEO_MODE_FORMAT7_0) return DC1394_INVALID_VIDEO_MODE;
    *w = F7_W; *h = F7_H;
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_format7_get_color_codings(dc1394camera_t *camera, dc1394video_mode_t mode,
                                               dc1394color_codings_t *codings) {
    (void)camera;
    if (mode != DC1394_VIDEO_MODE_FORMAT7_0) return DC1394_INVALID_VIDEO_MODE;
    static const dc1394color_coding_t offered[5] = {DC1394_COLOR_CODING_MONO8, DC1394_COLOR_CODING_RAW8,
        DC1394_COLOR_CODING_YUV422, DC1394_COLOR_CODING_RGB8, DC1394_COLOR_CODING_MONO16};
    codings->num = 5;
    memcpy(codings->codings, offered, sizeof offered);
    return DC1394_SUCCESS;
}

dc1394error_t dc1394_format7_set_roi(dc1394camera_t *camera, dc1394video_mode_t mode, dc1394color_coding_t coding,
                                     int32_t packet_size, int32_t left, int32_t top, int32_t width, int32_t height) {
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
    RET(err);
}

dc1394error_t dc1394_format7_get_roi(dc1394camera_t *camera, dc1394video_mode_t mode, dc1394color_coding_t *coding,
                                     uint32_t *packet_size, uint32_t *left, uint32_t *top, uint32_t *width,
                                     uint32_t *height) {
    if (mode != DC1394_VIDEO_MODE_FORMAT7_0) return DC1394_INVALID_VIDEO_MODE;
    LOCK;
    regs_t *r = REGS(camera);
    *coding = r->f7_coding; *packet_size = r->f7_packet; *left = r->f7_left; *top = r->f7_top;
    *width = r->f7_w; *height = r->f7_h;
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_format7_get_packets_per_frame(dc1394camera_t *camera, dc1394video_mode_t mode, uint32_t *ppf) {
    if (mode != DC1394_VIDEO_MODE_FORMAT7_0) return DC1394_INVALID_VIDEO_MODE;
    LOCK;
    *ppf = packets_per_frame(REGS(camera));
    RET(DC1394_SUCCESS);
}

/* ------------------------------------------------------------------ features */

static int feat_index(dc1394feature_t feature) {
    for (int f = 0; f < N_FEAT; f++) if (FEATS[f] == feature) return f;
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
    LOCK;
    *mode = REGS(camera)->feat_mode[f];
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_feature_set_mode(dc1394camera_t *camera, dc1394feature_t feature, dc1394feature_mode_t mode) {
    int f = feat_index(feature);
    if (f < 0) return DC1394_INVALID_FEATURE;
    if (mode < DC1394_FEATURE_MODE_MANUAL || mode > DC1394_FEATURE_MODE_ONE_PUSH_AUTO) return DC1394_INVALID_FEATURE_MODE;
    LOCK;
    REGS(camera)->feat_mode[f] = mode;
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_feature_set_value(dc1394camera_t *camera, dc1394feature_t feature, uint32_t value) {
    int f = feat_index(feature);
    if (f < 0 || feature == DC1394_FEATURE_WHITE_BALANCE) return DC1394_INVALID_FEATURE;
    if (value > FEAT_MAX[f]) return DC1394_REQ_VALUE_OUTSIDE_RANGE;
    LOCK;
    REGS(camera)->feat_value[f] = value;
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_feature_whitebalance_set_value(dc1394camera_t *camera, uint32_t u_b, uint32_t v_r) {
    if (u_b > 1023 || v_r > 1023) return DC1394_REQ_VALUE_OUTSIDE_RANGE;
    LOCK;
    REGS(camera)->wb_ub = u_b;
    REGS(camera)->wb_vr = v_r;
    RET(DC1394_SUCCESS);
}

/* ------------------------------------------------------------------ capture */

static struct timespec period(const fake_cam_t *f) {
    struct timespec t = {(time_t)(f->period_us / 1000000u), (long)(f->period_us % 1000000u) * 1000};
    return t;
}

static void arm(fake_cam_t *f, int on) {
    struct itimerspec spec = {{0, 0}, {0, 0}};
    if (on && !c_stall) {
        spec.it_value = spec.it_interval = period(f);
        f->t0_us = now_us(CLOCK_REALTIME) - (uint64_t)c_lag_us;
        f->captured = f->pending = 0;
    }
    timerfd_settime(f->fd, 0, &spec, NULL);
    f->armed = on && !c_stall;
}

dc1394error_t dc1394_video_set_transmission(dc1394camera_t *camera, dc1394switch_t pwr) {
    GUARD(camera);
    fake_cam_t *f = fc(camera);
    REGS(camera)->transmission = pwr == DC1394_ON;
    if (f->capturing) arm(f, pwr == DC1394_ON);
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_capture_setup(dc1394camera_t *camera, uint32_t num_dma_buffers, uint32_t flags) {
    uint32_t w = 0, h = 0, units = 0;
    dc1394color_coding_t c = DC1394_COLOR_CODING_MONO8;
    GUARD(camera);
    fake_cam_t *f = fc(camera);
    regs_t *r = REGS(camera);
    if (f->capturing) RET(DC1394_CAPTURE_IS_RUNNING);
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
    uint32_t stride = w * bytes_pp(c), f7 = r->mode == DC1394_VIDEO_MODE_FORMAT7_0;
    for (uint32_t i = 0; i < f->n_buf; i++) {
        dc1394video_frame_t *fr = &f->ring[i];
        fr->image = calloc(1, (size_t)stride * h);
        fr->size[0] = w; fr->size[1] = h;
        fr->position[0] = f7 ? r->f7_left : 0; fr->position[1] = f7 ? r->f7_top : 0;
        fr->color_coding = c; fr->color_filter = DC1394_COLOR_FILTER_RGGB; fr->yuv_byte_order = DC1394_BYTE_ORDER_UYVY;
        fr->data_depth = 8; fr->stride = stride; fr->video_mode = r->mode;
        fr->total_bytes = fr->allocated_image_bytes = (uint64_t)stride * h;
        fr->image_bytes = stride * h; fr->camera = camera; fr->id = i;
        f->drawn_x[i] = -1;
    }
    f->period_us = f7 ? (uint64_t)packets_per_frame(r) * 125u : (uint64_t)(1e6 / rate_fps(r->rate));
    f->fd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
    f->capturing = 1; f->next = 0;
    n_captures++;
    if (r->transmission) arm(f, 1);
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_capture_stop(dc1394camera_t *camera) {
    LOCK;
    fake_cam_t *f = fc(camera);
    if (!f->capturing) RET(DC1394_CAPTURE_IS_NOT_SET);
    close(f->fd);
    for (uint32_t i = 0; i < f->n_buf; i++) free(f->ring[i].image);
    free(f->ring); free(f->in_use); free(f->drawn_x);
    f->ring = NULL; f->fd = -1; f->capturing = 0;
    if (f->generation == generation) REGS(camera)->allocated = 0;
    RET(DC1394_SUCCESS);
}

int dc1394_capture_get_fileno(dc1394camera_t *camera) { return fc(camera)->fd; }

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
    f->captured += k; f->pending += (uint32_t)k;
    if (f->pending > f->n_buf) f->pending = f->n_buf;  /* the DMA ring overflowed: the oldest are lost */
}

dc1394error_t dc1394_capture_dequeue(dc1394camera_t *camera, dc1394capture_policy_t policy,
                                     dc1394video_frame_t **frame) {
    LOCK;
    fake_cam_t *f = fc(camera);
    *frame = NULL;
    n_dequeues++;
    if (!f->capturing) RET(DC1394_CAPTURE_IS_NOT_SET);
    if (policy != DC1394_CAPTURE_POLICY_POLL) RET(DC1394_INVALID_CAPTURE_POLICY);  /* WAIT: not modelled */
    if (stale(camera) || n_dequeues == c_fail_at) { say("fake: dequeue failed"); RET(DC1394_FAILURE); }
    if (!f->armed) RET(DC1394_SUCCESS);
    take_expirations(f);
    uint32_t slot = f->next;
    if (f->pending == 0 || f->in_use[slot]) RET(DC1394_SUCCESS);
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
        struct itimerspec spec = {period(f), {0, 1}};
        f->pending--; f->captured--;  /* the immediate expiry adds it back */
        timerfd_settime(f->fd, 0, &spec, NULL);
    }
    last_ts = (long long)fr->timestamp; last_n = (long long)n;
    if (++n_served == c_drop_after) {  /* unplugged: every handle goes stale, the bus forgets its allocations */
        dropped_until_us = now_us(CLOCK_MONOTONIC) + (uint64_t)c_drop_ms * 1000u;
        generation++;
        for (int i = 0; i < MAX_CAMS; i++) regs[i].allocated = 0;
    }
    RET(DC1394_SUCCESS);
}

dc1394error_t dc1394_capture_enqueue(dc1394camera_t *camera, dc1394video_frame_t *frame) {
    LOCK;
    fake_cam_t *f = fc(camera);
    if (!f->capturing || frame < f->ring || frame >= f->ring + f->n_buf || !f->in_use[frame->id])
        RET(DC1394_INVALID_ARGUMENT_VALUE);
    f->in_use[frame->id] = 0;
    n_enqueues++;
    if (c_poison) { memset(frame->image, 0x5A, frame->image_bytes); f->drawn_x[frame->id] = -1; }
    RET(DC1394_SUCCESS);
}

dc1394bool_t dc1394_capture_is_frame_corrupt(dc1394camera_t *camera, dc1394video_frame_t *frame) {
    uint64_t n = (frame->timestamp - fc(camera)->t0_us) / (fc(camera)->period_us ? fc(camera)->period_us : 1);
    return c_corrupt_every > 0 && n % (uint64_t)c_corrupt_every == (uint64_t)c_corrupt_every - 1;
}

/* ------------------------------------------------------------------ errors and log */

const char *dc1394_error_get_string(dc1394error_t error) {
    static const char *text[] = {"Success", "Generic failure", "This node is not a camera",  /* libdc1394's own */
        "Function not supported by this camera", "Camera not initialized", "Memory allocation failure",
        "Tagged register not found", "Could not allocate an ISO channel", "Could not allocate bandwidth", "IOCTL failure",
        "Capture is not set", "Capture is running", "RAW1394 failure", "Format_7 Error_flag_1 is set",
        "Format_7 Error_flag_2 is set", "Invalid argument value", "Requested value is out of range", "Invalid feature",
        "Invalid video format", "Invalid video mode", "Invalid framerate", "Invalid trigger mode",
        "Invalid trigger source", "Invalid ISO speed", "Invalid IIDC version", "Invalid Format_7 color coding",
        "Invalid Format_7 elementary Bayer tile", "Invalid capture mode", "Invalid error code", "Invalid Bayer method",
        "Invalid video1394 device", "Invalid operation mode", "Invalid trigger polarity", "Invalid feature mode",
        "Invalid log type", "Invalid byte order", "Invalid stereo method", "Basler error: no more SFF chunks",
        "Basler error: corrupted SFF chunk", "Basler error: unknown SFF chunk"};
    int i = -(int)error;
    return i >= 0 && i < (int)(sizeof text / sizeof text[0]) ? text[i] : "Invalid error code";
}

dc1394error_t dc1394_log_register_handler(dc1394log_t type, void (*handler)(dc1394log_t, const char *, void *),
                                          void *user) {
    if (type == DC1394_LOG_ERROR) { log_handler = handler; log_user = user; }
    return DC1394_SUCCESS;
}
