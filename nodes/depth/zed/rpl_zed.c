/* rpl-depth's shim over the ZED SDK's C API (zed-c-api, libsl_zed_c): a small, stable ABI for
 * the depth driver. Compiled by build.rs only with the `zed-sdk` feature, against the headers
 * installed with the SDK, so the SDK's struct layouts and enum values (which change between
 * releases) come from those headers; this file names fields and enumerators only.
 *
 * Every function returns 0 or the SDK's error code (SL_ERROR_CODE, negative = warning). */
#include <stdbool.h>
#include <string.h>

#include <sl/c_api/zed_interface.h>

/* Our codes for the settings the driver exposes (rpl_depth::zed). */
static enum SL_RESOLUTION resolution(int code) {
    switch (code) {
    case 0: return SL_RESOLUTION_HD2K;
    case 1: return SL_RESOLUTION_HD1080;
    case 2: return SL_RESOLUTION_HD720;
    default: return SL_RESOLUTION_VGA;
    }
}

static enum SL_DEPTH_MODE depth_mode(int code) {
    switch (code) {
    case 0: return SL_DEPTH_MODE_PERFORMANCE;
    case 1: return SL_DEPTH_MODE_QUALITY;
    case 2: return SL_DEPTH_MODE_ULTRA;
    default: return SL_DEPTH_MODE_NEURAL;
    }
}

/* The C API holds this many cameras (MAX_CAMERA_PLUGIN in its default build). */
#define SLOTS 4
static void *mats[SLOTS];

int rpl_zed_open(int id, unsigned int serial, int res, int fps, int mode, float min_m,
                 float max_m, int width, int height) {
    if (id < 0 || id >= SLOTS || width <= 0 || height <= 0) return -100;
    /* False when the slot exists already (a reopen after a close): the slot is reused. */
    (void)sl_create_camera(id);
    struct SL_InitParameters p;
    memset(&p, 0, sizeof p);
    p.input_type = SL_INPUT_TYPE_USB;
    p.resolution = resolution(res);
    p.camera_fps = fps;
    p.camera_device_id = id;
    p.camera_image_flip = SL_FLIP_MODE_AUTO;
    p.depth_mode = depth_mode(mode);
    p.depth_stabilization = 30; /* 0-100 since SDK 4; 30 is the SDK's default */
    p.depth_minimum_distance = min_m;
    p.depth_maximum_distance = max_m;
    p.coordinate_unit = SL_UNIT_METER;
    p.coordinate_system = SL_COORDINATE_SYSTEM_IMAGE;
    p.sdk_gpu_id = -1;
    p.sdk_verbose = 0;
    p.sensors_required = false;
    p.enable_image_enhancement = true;
    p.open_timeout_sec = 5.0f;
    int err = sl_open_camera(id, &p, serial, "", "", 0, 0, "", "", "");
    if (err != 0) {
        sl_close_camera(id);
        return err;
    }
    mats[id] = sl_mat_create_new(width, height, SL_MAT_TYPE_F32_C1, SL_MEM_CPU);
    if (!mats[id]) {
        sl_close_camera(id);
        return -102;
    }
    return 0;
}

/* Grabs a frame and copies its depth (metres, width x height, the ZED's NaN / -inf / +inf for
 * occluded / too close / too far) into `out` (row-major, no padding); `stamp_ns` = capture
 * time (ns since the epoch). Runtime settings are the SDK's documented defaults (confidence
 * 95, texture confidence 100, saturated areas removed, no fill); fields not named stay zero. */
int rpl_zed_grab_depth(int id, float *out, int width, int height, unsigned long long *stamp_ns) {
    if (id < 0 || id >= SLOTS || !mats[id]) return -100;
    struct SL_RuntimeParameters rt;
    memset(&rt, 0, sizeof rt);
    rt.reference_frame = SL_REFERENCE_FRAME_CAMERA;
    rt.enable_depth = true;
    rt.confidence_threshold = 95;
    rt.texture_confidence_threshold = 100;
    rt.remove_saturated_areas = true;
    int err = sl_grab(id, &rt);
    if (err != 0) return err;
    err = sl_retrieve_measure(id, mats[id], SL_MEASURE_DEPTH, SL_MEM_CPU, width, height, NULL);
    if (err != 0) return err;
    if (sl_mat_get_width(mats[id]) != width || sl_mat_get_height(mats[id]) != height) return -103;
    const unsigned char *src = (const unsigned char *)sl_mat_get_ptr(mats[id], SL_MEM_CPU);
    int step = sl_mat_get_step_bytes(mats[id], SL_MEM_CPU);
    if (!src || step < width * (int)sizeof(float)) return -104;
    for (int v = 0; v < height; v++)
        memcpy(out + (size_t)v * width, src + (size_t)v * step, (size_t)width * sizeof(float));
    *stamp_ns = sl_get_image_timestamp(id);
    return 0;
}

/* The left camera's intrinsics at the native resolution (the SDK does not scale them to the
 * retrieved size) and that resolution. */
int rpl_zed_intrinsics(int id, float *fx, float *fy, float *cx, float *cy, int *width,
                       int *height) {
    if (id < 0 || id >= SLOTS || !mats[id]) return -100;
    struct SL_CameraInformation *info = sl_get_camera_information(id, 0, 0);
    if (!info) return -105;
    struct SL_CameraParameters *l = &info->camera_configuration.calibration_parameters.left_cam;
    *fx = l->fx;
    *fy = l->fy;
    *cx = l->cx;
    *cy = l->cy;
    *width = (int)l->image_size.width;
    *height = (int)l->image_size.height;
    return 0;
}

void rpl_zed_close(int id) {
    if (id < 0 || id >= SLOTS) return;
    if (mats[id]) sl_mat_free(mats[id], SL_MEM_CPU);
    mats[id] = NULL;
    sl_close_camera(id);
}
