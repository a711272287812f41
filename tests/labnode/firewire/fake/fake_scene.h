/* The fake camera's picture, for fake_dc1394.c: a grey ramp with a green marker (RGB 0, 200, 0)
 * over the middle half of the rows that moves 5 px a frame, written in an IIDC colour coding.
 * Pure functions of the frame number; included once, by fake_dc1394.c. */
#ifndef FAKE_SCENE_H
#define FAKE_SCENE_H
#include <dc1394/dc1394.h>
#include <stdint.h>
#include <string.h>

enum { MARK_W = 16 };

/* The marker's left column in frame n. */
static int marker_x(uint64_t n, uint32_t w) { return 40 + (int)((n * 5) % (w > 96 ? w - 96 : 1)); }

/* The scene of frame n at (x, y): a grey ramp, and the green marker over the middle half. */
static void scene(uint64_t n, uint32_t x, uint32_t y, uint32_t w, uint32_t h, uint8_t rgb[3]) {
    int mx = marker_x(n, w);
    int marker = (int)x >= mx && (int)x < mx + MARK_W && y >= h / 4 && y < 3 * h / 4;
    uint8_t v = (uint8_t)(60 + 100 * x / w + (y * 8 / h));
    rgb[0] = rgb[2] = marker ? 0 : v;
    rgb[1] = marker ? 200 : v;
}

static uint8_t clamp8(double v) { return (uint8_t)(v < 0 ? 0 : v > 255 ? 255 : v + 0.5); }
static uint8_t luma(const uint8_t p[3]) { return clamp8(0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]); }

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
            case DC1394_COLOR_CODING_MONO8: row[x] = luma(a); row[x + 1] = luma(b); break;
            case DC1394_COLOR_CODING_RAW8:  /* RGGB tile */
                row[x] = (y & 1) ? a[1] : a[0]; row[x + 1] = (y & 1) ? b[2] : b[1]; break;
            default: {  /* YUV422, UYVY */
                double r = (a[0] + b[0]) / 2.0, g = (a[1] + b[1]) / 2.0, bl = (a[2] + b[2]) / 2.0;
                row[2 * x] = clamp8(128 - 0.168736 * r - 0.331264 * g + 0.5 * bl);
                row[2 * x + 1] = luma(a);
                row[2 * x + 2] = clamp8(128 + 0.5 * r - 0.418688 * g - 0.081312 * bl);
                row[2 * x + 3] = luma(b);
            }
            }
        }
    }
}

#endif
