/*
 * misuse: the C interface's contract, tested from C. Every misuse a C caller can make through
 * the interface — NULL handles and out-parameters, unknown enum codes, tensors of the wrong
 * shape or dtype, buffers too short for their shape, malformed frames, a session used after its
 * model was freed, two threads on one session — must come back as a status code and a message
 * naming what is wrong, never as a crash. Also: caller buffers and files give the same outputs,
 * several threads with a session each give equal outputs, and the metrics of a golden scene
 * equal the official values.
 *
 *   misuse [--no-model] [GOLDEN_DIR]      (default tests/golden: run from the repository root)
 *
 * --no-model leaves out what needs a model (loading, forward passes, threads): the rest runs
 * in a minute under valgrind, where one forward pass takes many.
 *
 * Prints one line per check and "N passed, N failed"; the exit status is 1 if any failed.
 */
/* clock_gettime, pthread barriers, mkstemps: POSIX beyond C11. */
#define _GNU_SOURCE
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "strajnet.h"

static int passed, failed;

static void expect(int ok, const char *what) {
    if (ok) {
        passed++;
        printf("ok   %s\n", what);
    } else {
        failed++;
        printf("FAIL %s\n", what);
    }
}

/* A call that must fail with `want` and a message containing `needle`. */
static void expect_error(StrajnetStatus got, StrajnetStatus want, const char *needle, const char *call) {
    int ok = got == want && strstr(strajnet_last_error(), needle) != NULL;
    if (ok) passed++;
    else failed++;
    printf("%s %s\n     -> %s: %s\n", ok ? "ok  " : "FAIL", call, strajnet_status_name(got), strajnet_last_error());
    if (!ok) printf("     expected %s with \"%s\"\n", strajnet_status_name(want), needle);
}
#define EXPECT_ERROR(call, want, needle) expect_error((call), (want), (needle), #call)

/* A call that must succeed for the rest to make sense. */
#define MUST(call)                                                                                            \
    do {                                                                                                      \
        StrajnetStatus s_ = (call);                                                                           \
        if (s_ != STRAJNET_OK) {                                                                              \
            printf("FAIL %s\n     -> %s: %s (cannot go on)\n", #call, strajnet_status_name(s_), strajnet_last_error()); \
            exit(1);                                                                                          \
        }                                                                                                     \
    } while (0)

static const char *INPUT_NAMES[5] = {"input.ogm", "input.map_image", "input.vec_flow", "input.actors", "input.occl_actors"};
enum { ACTORS = 3 };

static char *path_in(const char *dir, const char *file) {
    size_t n = strlen(dir) + strlen(file) + 2;
    char *p = malloc(n);
    if (!p) exit(1);
    snprintf(p, n, "%s/%s", dir, file);
    return p;
}

/* The logits of the session's last run, copied (the caller frees them). */
static float *copy_logits(StrajnetSession *s, size_t *bytes) {
    StrajnetTensor t;
    MUST(strajnet_session_output(s, "output.logits", &t));
    float *copy = malloc(t.byte_len);
    if (!copy) exit(1);
    memcpy(copy, t.data, t.byte_len);
    *bytes = t.byte_len;
    return copy;
}

static void basics(void) {
    expect(strlen(strajnet_version()) > 0, "strajnet_version is a string");
    expect(strcmp(strajnet_last_error(), "") == 0, "no last error before a failure");
    expect(strcmp(strajnet_status_name(STRAJNET_ERROR_INPUT), "STRAJNET_ERROR_INPUT") == 0, "status names");
    expect(strcmp(strajnet_status_name(999), "STRAJNET_UNKNOWN_STATUS") == 0, "an unknown status has a name too");
    strajnet_model_free(NULL);
    strajnet_session_free(NULL);
    strajnet_tensors_free(NULL);
    strajnet_georef_free(NULL);
    expect(1, "freeing NULL handles is a no-op");
    const char *name = NULL;
    MUST(strajnet_metric_name(0, &name));
    expect(strcmp(name, "vehicles_observed_auc") == 0, "metric 0 is vehicles_observed_auc");
    EXPECT_ERROR(strajnet_metric_name(STRAJNET_METRICS, &name), STRAJNET_ERROR_ARGUMENT, "out of range");
}

static void null_arguments(void) {
    StrajnetModel *model = NULL;
    StrajnetSession *session = NULL;
    StrajnetTensors *set = NULL;
    StrajnetTensor t;
    StrajnetModelOptions options;
    StrajnetCell cell;
    StrajnetSceneMetrics metrics;
    StrajnetPoint p = {0, 0};
    EXPECT_ERROR(strajnet_model_options_default(NULL), STRAJNET_ERROR_NULL, "`out`");
    EXPECT_ERROR(strajnet_model_load(NULL, &model), STRAJNET_ERROR_NULL, "`options`");
    MUST(strajnet_model_options_default(&options));
    EXPECT_ERROR(strajnet_model_load(&options, NULL), STRAJNET_ERROR_NULL, "`out`");
    EXPECT_ERROR(strajnet_model_info(NULL, NULL), STRAJNET_ERROR_NULL, "`model`");
    EXPECT_ERROR(strajnet_session_new(NULL, &session), STRAJNET_ERROR_NULL, "`model`");
    EXPECT_ERROR(strajnet_session_run(NULL, &t, 1), STRAJNET_ERROR_NULL, "`session`");
    EXPECT_ERROR(strajnet_session_run_tensors(NULL, NULL), STRAJNET_ERROR_NULL, "`session`");
    EXPECT_ERROR(strajnet_session_output(NULL, "output.logits", &t), STRAJNET_ERROR_NULL, "`session`");
    EXPECT_ERROR(strajnet_tensors_open(NULL, &set), STRAJNET_ERROR_NULL, "`path`");
    EXPECT_ERROR(strajnet_tensors_get(NULL, "x", &t), STRAJNET_ERROR_NULL, "`tensors`");
    EXPECT_ERROR(strajnet_frame_validate(NULL), STRAJNET_ERROR_NULL, "`frame`");
    EXPECT_ERROR(strajnet_georef_world_to_cell(NULL, STRAJNET_GRID_OUTPUT, p, &cell), STRAJNET_ERROR_NULL, "`georef`");
    EXPECT_ERROR(strajnet_scene_metrics(NULL, 7, 0, &metrics), STRAJNET_ERROR_NULL, "`tensors`");
    expect(model == NULL && session == NULL && set == NULL, "out-parameters untouched on failure");
}

static void bad_options(int with_weights) {
    StrajnetModel *model = NULL;
    StrajnetModelOptions o;
    MUST(strajnet_model_options_default(&o));
    o.backend = 7;
    EXPECT_ERROR(strajnet_model_load(&o, &model), STRAJNET_ERROR_ARGUMENT, "backend code 7");
    MUST(strajnet_model_options_default(&o));
    o.preset = 9;
    EXPECT_ERROR(strajnet_model_load(&o, &model), STRAJNET_ERROR_ARGUMENT, "preset code 9");
    if (with_weights) { /* the weights are made before Model::load refuses the combination */
        MUST(strajnet_model_options_default(&o));
        o.backend = STRAJNET_BACKEND_CPU;
        o.precision = STRAJNET_PRECISION_F16;
        EXPECT_ERROR(strajnet_model_load(&o, &model), STRAJNET_ERROR_CONFIG, "f16");
    }
    MUST(strajnet_model_options_default(&o));
    o.weights = "/nonexistent/weights.safetensors";
    EXPECT_ERROR(strajnet_model_load(&o, &model), STRAJNET_ERROR_IO, "/nonexistent/weights.safetensors");
    MUST(strajnet_model_options_default(&o));
    o.preset = STRAJNET_PRESET_CHALLENGE;
    o.input_grid = 256;
    EXPECT_ERROR(strajnet_model_load(&o, &model), STRAJNET_ERROR_CONFIG, "needs a 512x512 input grid");
    expect(model == NULL, "no model from bad options");
}

static StrajnetModel *load_cpu_model(void) {
    StrajnetModelOptions o;
    MUST(strajnet_model_options_default(&o));
    o.backend = STRAJNET_BACKEND_CPU;
    StrajnetModel *model = NULL;
    MUST(strajnet_model_load(&o, &model));
    return model;
}

static void model_figures(StrajnetModel *model) {
    StrajnetModelInfo info;
    MUST(strajnet_model_info(model, &info));
    printf("     model: %s, %zu parameters, %s, %zu note(s)\n", info.device, info.parameters, info.weights, info.note_count);
    expect(info.preset == STRAJNET_PRESET_PAPER && info.input_grid == 256 && !info.is_gpu, "a paper model on the CPU");
    expect(info.parameters == 13277788, "the paper preset's 13,277,788 parameters");
    const char *note;
    EXPECT_ERROR(strajnet_model_note(model, info.note_count, &note), STRAJNET_ERROR_ARGUMENT, "out of range");
    uint64_t bytes = 0, with_inter = 0;
    MUST(strajnet_model_activation_bytes(model, 1, false, &bytes));
    MUST(strajnet_model_activation_bytes(model, 1, true, &with_inter));
    printf("     activations: %.1f MiB, %.1f MiB with intermediates\n", bytes / 1048576.0, with_inter / 1048576.0);
    expect(bytes > 0 && with_inter > bytes, "activation bytes, more when intermediates are kept");
    EXPECT_ERROR(strajnet_model_activation_bytes(model, 0, false, &bytes), STRAJNET_ERROR_INPUT, "batch size 0");
    StrajnetPlanMemory m;
    MUST(strajnet_gpu_plan_memory(STRAJNET_PRESET_PAPER, 1, STRAJNET_PRECISION_F32, &m));
    printf("     GPU plan, paper, batch 1, f32: %.1f MiB (weights %.1f, activations %.1f)\n", m.total / 1048576.0,
           m.weights / 1048576.0, m.pool / 1048576.0);
    expect(m.total == m.weights + m.inputs + m.output + m.pool && m.pool < m.pool_no_reuse, "GPU plan memory adds up");
    EXPECT_ERROR(strajnet_gpu_plan_memory(STRAJNET_PRESET_AUTO, 1, STRAJNET_PRECISION_F32, &m), STRAJNET_ERROR_ARGUMENT,
                 "preset code 0");
}

/* Runs with caller tensors that are wrong in one way each; `in` holds the five right ones. */
static void bad_inputs(StrajnetSession *s, const StrajnetTensor in[5]) {
    StrajnetTensor bad[6];
    memcpy(bad, in, 5 * sizeof *in);
    bad[ACTORS].shape[1] = 47;
    bad[ACTORS].byte_len = 47 * 11 * 8 * 4;
    EXPECT_ERROR(strajnet_session_run(s, bad, 5), STRAJNET_ERROR_INPUT, "input `input.actors`: shape [1, 47, 11, 8]");
    memcpy(bad, in, 5 * sizeof *in);
    bad[ACTORS].dtype = STRAJNET_DTYPE_I32;
    EXPECT_ERROR(strajnet_session_run(s, bad, 5), STRAJNET_ERROR_INPUT, "input `input.actors`: dtype I32");
    memcpy(bad, in, 5 * sizeof *in);
    bad[ACTORS].byte_len -= 4;
    EXPECT_ERROR(strajnet_session_run(s, bad, 5), STRAJNET_ERROR_INPUT, "input `input.actors`: buffer of 16892 bytes");
    memcpy(bad, in, 5 * sizeof *in);
    bad[ACTORS].dtype = 99;
    EXPECT_ERROR(strajnet_session_run(s, bad, 5), STRAJNET_ERROR_INPUT, "dtype code 99");
    memcpy(bad, in, 5 * sizeof *in);
    bad[ACTORS].rank = 9;
    EXPECT_ERROR(strajnet_session_run(s, bad, 5), STRAJNET_ERROR_INPUT, "rank 9");
    memcpy(bad, in, 5 * sizeof *in);
    bad[2] = in[4]; /* input.vec_flow left out */
    EXPECT_ERROR(strajnet_session_run(s, bad, 4), STRAJNET_ERROR_INPUT, "input `input.vec_flow`: missing");
    memcpy(bad, in, 5 * sizeof *in);
    bad[5] = in[1];
    EXPECT_ERROR(strajnet_session_run(s, bad, 6), STRAJNET_ERROR_INPUT, "given twice");
    memcpy(bad, in, 5 * sizeof *in);
    bad[ACTORS].data = NULL;
    EXPECT_ERROR(strajnet_session_run(s, bad, 5), STRAJNET_ERROR_NULL, "`inputs[3].data` is NULL (tensor `input.actors`, 16896 bytes)");
    memcpy(bad, in, 5 * sizeof *in);
    bad[0].name = NULL;
    EXPECT_ERROR(strajnet_session_run(s, bad, 5), STRAJNET_ERROR_NULL, "inputs[0].name");
    EXPECT_ERROR(strajnet_session_run(s, NULL, 5), STRAJNET_ERROR_NULL, "`inputs`");
    float *nan_actors = malloc(in[ACTORS].byte_len);
    if (!nan_actors) exit(1);
    memcpy(nan_actors, in[ACTORS].data, in[ACTORS].byte_len);
    nan_actors[17] = NAN;
    memcpy(bad, in, 5 * sizeof *in);
    bad[ACTORS].data = nan_actors;
    EXPECT_ERROR(strajnet_session_run(s, bad, 5), STRAJNET_ERROR_INPUT, "non-finite value NaN at flat index 17");
    free(nan_actors);
    StrajnetTensor view;
    EXPECT_ERROR(strajnet_session_output(s, "output.logits", &view), STRAJNET_ERROR_STATE, "no outputs");
}

/* The same forward pass from caller buffers and from a set; derived outputs; the bad inputs. */
static float *forward_passes(StrajnetSession *s, const StrajnetTensors *file, size_t *bytes) {
    StrajnetTensor in[5], view;
    for (int i = 0; i < 5; i++) MUST(strajnet_tensors_get(file, INPUT_NAMES[i], &in[i]));
    EXPECT_ERROR(strajnet_session_output(s, "output.logits", &view), STRAJNET_ERROR_STATE, "no outputs");
    MUST(strajnet_session_run(s, in, 5));
    size_t n;
    float *from_buffers = copy_logits(s, &n);
    MUST(strajnet_session_run_tensors(s, file));
    float *from_set = copy_logits(s, bytes);
    expect(n == *bytes && n == 256 * 256 * 32 * 4 && memcmp(from_buffers, from_set, n) == 0,
           "caller buffers and a tensor set give the same logits, bit for bit");
    free(from_buffers);
    MUST(strajnet_session_output(s, "output.observed_occupancy", &view));
    const float *p = view.data;
    expect(view.rank == 4 && view.shape[1] == 8 && view.byte_len == 8 * 256 * 256 * 4 &&
               fabsf(p[0] - 1 / (1 + expf(-from_set[0]))) < 1e-6f,
           "output.observed_occupancy is [1,8,256,256], the sigmoid of the logits");
    MUST(strajnet_session_output(s, "output.flow", &view));
    expect(view.rank == 5 && view.shape[4] == 2, "output.flow is [1,8,256,256,2]");
    EXPECT_ERROR(strajnet_session_output(s, "output.nope", &view), STRAJNET_ERROR_TENSOR, "`output.nope`: not an output");
    bad_inputs(s, in);
    return from_set;
}

struct worker {
    StrajnetSession *session;
    const StrajnetTensors *inputs;
    pthread_barrier_t *start;
    StrajnetStatus status;
    char message[512];
};

static void *run_once(void *arg) {
    struct worker *w = arg;
    if (w->start) pthread_barrier_wait(w->start);
    w->status = strajnet_session_run_tensors(w->session, w->inputs);
    /* The last error is per thread: read it on the thread that failed. */
    snprintf(w->message, sizeof w->message, "%s", w->status == STRAJNET_OK ? "" : strajnet_last_error());
    return NULL;
}

/* Several sessions on one model, one thread each: outputs equal to the single-threaded run. */
static void threads_with_own_sessions(StrajnetModel *model, const StrajnetTensors *inputs, const float *want, size_t bytes) {
    enum { N = 3 };
    struct worker w[N];
    pthread_t t[N];
    for (int i = 0; i < N; i++) {
        w[i] = (struct worker){NULL, inputs, NULL, -1, ""};
        MUST(strajnet_session_new(model, &w[i].session));
        pthread_create(&t[i], NULL, run_once, &w[i]);
    }
    int equal = 1;
    for (int i = 0; i < N; i++) {
        pthread_join(t[i], NULL);
        size_t n = 0;
        float *got = w[i].status == STRAJNET_OK ? copy_logits(w[i].session, &n) : NULL;
        equal &= got && n == bytes && memcmp(got, want, bytes) == 0;
        free(got);
        strajnet_session_free(w[i].session);
    }
    expect(equal, "3 threads, a session each on one model: logits equal to the single-threaded run, bit for bit");
}

/* Two threads on one session at once: one runs, the other is told the session is busy. */
static void two_threads_on_one_session(StrajnetSession *s, const StrajnetTensors *inputs) {
    pthread_barrier_t start;
    pthread_barrier_init(&start, NULL, 2);
    struct worker w[2] = {{s, inputs, &start, -1, ""}, {s, inputs, &start, -1, ""}};
    pthread_t t[2];
    for (int i = 0; i < 2; i++) pthread_create(&t[i], NULL, run_once, &w[i]);
    for (int i = 0; i < 2; i++) pthread_join(t[i], NULL);
    pthread_barrier_destroy(&start);
    int one_each = (w[0].status == STRAJNET_OK && w[1].status == STRAJNET_ERROR_BUSY) ||
                   (w[1].status == STRAJNET_OK && w[0].status == STRAJNET_ERROR_BUSY);
    const char *busy = w[0].status == STRAJNET_ERROR_BUSY ? w[0].message : w[1].message;
    printf("     statuses %s, %s: \"%s\"\n", strajnet_status_name(w[0].status), strajnet_status_name(w[1].status), busy);
    expect(one_each && strstr(busy, "another thread"), "two threads on one session: one runs, the other gets STRAJNET_ERROR_BUSY");
}

/* A frame of one agent, the ego, valid over its whole history; no map, no lights. */
struct tiny_frame {
    int32_t type[2];
    double x[2 * STRAJNET_HISTORY], y[2 * STRAJNET_HISTORY];
    float heading[2 * STRAJNET_HISTORY], length[2 * STRAJNET_HISTORY], width[2 * STRAJNET_HISTORY];
    float vx[2 * STRAJNET_HISTORY], vy[2 * STRAJNET_HISTORY];
    uint8_t valid[2 * STRAJNET_HISTORY];
    double map_x[3], map_y[3];
    int32_t map_type[3];
    int64_t map_id[3];
    double light_x[1], light_y[1];
    int32_t light_state[1];
    StrajnetFrame frame;
};

static void tiny_frame(struct tiny_frame *f) {
    memset(f, 0, sizeof *f);
    f->type[0] = 1;
    for (size_t s = 0; s < STRAJNET_HISTORY; s++) {
        f->x[s] = 1000 + 0.5 * s;
        f->y[s] = -2000;
        f->length[s] = 4.5f;
        f->width[s] = 2;
        f->vx[s] = 5;
        f->valid[s] = 1;
    }
    for (int i = 0; i < 3; i++) {
        f->map_x[i] = 990 + 10 * i;
        f->map_y[i] = -2003;
        f->map_type[i] = 15;
        f->map_id[i] = 7;
    }
    f->light_x[0] = 1020;
    f->light_y[0] = -2000;
    f->light_state[0] = 6;
    StrajnetFrame *fr = &f->frame;
    fr->agents = (StrajnetAgents){1,       f->type,   NULL,  f->x,  f->y,    f->heading, f->length,
                                  f->width, f->vx, f->vy, f->valid, NULL, NULL};
    fr->map = (StrajnetMapPoints){3, f->map_x, f->map_y, NULL, f->map_type, f->map_id};
    fr->lights = (StrajnetLights){1, f->light_x, f->light_y, f->light_state};
}

static void bad_frames(void) {
    struct tiny_frame f;
    tiny_frame(&f);
    MUST(strajnet_frame_validate(&f.frame));
    f.frame.ego = 1;
    EXPECT_ERROR(strajnet_frame_validate(&f.frame), STRAJNET_ERROR_FRAME, "frame `ego`: is 1, but the frame has 1 agents");
    tiny_frame(&f);
    f.valid[STRAJNET_HISTORY - 1] = 0;
    EXPECT_ERROR(strajnet_frame_validate(&f.frame), STRAJNET_ERROR_FRAME, "not valid at the current step");
    tiny_frame(&f);
    f.type[0] = 9;
    EXPECT_ERROR(strajnet_frame_validate(&f.frame), STRAJNET_ERROR_FRAME, "frame `agents/type`: agent 0 has type 9");
    tiny_frame(&f);
    f.heading[4] = NAN;
    EXPECT_ERROR(strajnet_frame_validate(&f.frame), STRAJNET_ERROR_FRAME, "frame `agents/heading`: agent 0 step 4 is NaN");
    tiny_frame(&f);
    f.length[2] = -1;
    EXPECT_ERROR(strajnet_frame_validate(&f.frame), STRAJNET_ERROR_FRAME, "frame `agents/length`");
    tiny_frame(&f);
    f.map_type[1] = 21;
    EXPECT_ERROR(strajnet_frame_validate(&f.frame), STRAJNET_ERROR_FRAME, "frame `map/type`: point 1 has type 21");
    tiny_frame(&f);
    f.light_state[0] = 9;
    EXPECT_ERROR(strajnet_frame_validate(&f.frame), STRAJNET_ERROR_FRAME, "frame `lights/state`");
    tiny_frame(&f);
    f.frame.agents.x = NULL;
    EXPECT_ERROR(strajnet_frame_validate(&f.frame), STRAJNET_ERROR_NULL, "`frame->agents.x` is NULL (11 values needed)");
    tiny_frame(&f);
    f.frame.map.polyline_id = NULL;
    EXPECT_ERROR(strajnet_frame_validate(&f.frame), STRAJNET_ERROR_NULL, "frame->map.polyline_id");
    tiny_frame(&f);
    f.heading[0] = NAN; /* an invalid state may hold anything */
    f.valid[0] = 0;
    expect(strajnet_frame_validate(&f.frame) == STRAJNET_OK, "the values of an invalid state are not read");
}

/* A frame's inputs and georeference, and misuse of them (no model needed). */
static void frames_and_georef(void) {
    struct tiny_frame f;
    tiny_frame(&f);
    StrajnetTensors *inputs = NULL;
    EXPECT_ERROR(strajnet_frame_inputs(&f.frame, STRAJNET_PRESET_AUTO, &inputs), STRAJNET_ERROR_ARGUMENT, "preset code 0");
    MUST(strajnet_frame_inputs(&f.frame, STRAJNET_PRESET_PAPER, &inputs));
    size_t count = 0;
    StrajnetTensor ogm;
    MUST(strajnet_tensors_count(inputs, &count));
    MUST(strajnet_tensors_get(inputs, "input.ogm", &ogm));
    expect(count == 5 && ogm.dtype == STRAJNET_DTYPE_U8 && ogm.rank == 5 && ogm.shape[1] == 256 && ogm.shape[4] == 2,
           "a frame's inputs: five tensors, input.ogm U8 [1,256,256,11,2]");
    strajnet_tensors_free(inputs);

    StrajnetGeoref *g = NULL, *pose = NULL;
    StrajnetPoint ego = {1005, -2000}, back;
    StrajnetCell cell;
    MUST(strajnet_georef_new(&f.frame, STRAJNET_PRESET_PAPER, &g));
    EXPECT_ERROR(strajnet_georef_world_to_cell(g, 5, ego, &cell), STRAJNET_ERROR_ARGUMENT, "grid code 5");
    MUST(strajnet_georef_world_to_cell(g, STRAJNET_GRID_OUTPUT, ego, &cell));
    expect(fabs(cell.row - 192) < 1e-9 && fabs(cell.col - 128) < 1e-9, "the ego's current position is cell (192, 128)");
    MUST(strajnet_georef_from_pose(1005, -2000, 0, STRAJNET_PRESET_CHALLENGE, &pose));
    MUST(strajnet_georef_world_to_cell(pose, STRAJNET_GRID_INPUT, ego, &cell));
    expect(fabs(cell.row - 320) < 1e-9 && fabs(cell.col - 256) < 1e-9, "the challenge input grid has the ego at (320, 256)");
    cell.row += 10.25;
    MUST(strajnet_georef_cell_to_world(pose, STRAJNET_GRID_INPUT, cell, &back));
    /* 1e-6: the pipeline rotates by the f32 angle pi/2 - heading, whose cosine is -4e-8. */
    expect(fabs(back.x - (1005 - 10.25 / 3.2)) < 1e-6 && fabs(back.y + 2000) < 1e-6,
           "10.25 rows down the grid is 10.25 / 3.2 m behind an ego heading east");
    strajnet_georef_free(pose);
    strajnet_georef_free(g);
    g = NULL;
    f.frame.ego = 3;
    EXPECT_ERROR(strajnet_georef_new(&f.frame, STRAJNET_PRESET_PAPER, &g), STRAJNET_ERROR_FRAME, "frame `ego`");
    expect(g == NULL, "no georeference for a bad frame");
}

/* A forward pass on a frame and the occupancy at world points, and misuse of the queries. */
static void frame_queries(StrajnetSession *fresh) {
    struct tiny_frame f;
    tiny_frame(&f);
    StrajnetGeoref *g = NULL;
    StrajnetPoint points[2] = {{1005, -2000}, {1005, -1900}};
    float observed[2], occluded[2];
    StrajnetPointQuery q = {0, 0, points, 2};
    MUST(strajnet_georef_new(&f.frame, STRAJNET_PRESET_PAPER, &g));
    EXPECT_ERROR(strajnet_occupancy_at(g, fresh, &q, observed, occluded), STRAJNET_ERROR_STATE, "no outputs");
    MUST(strajnet_session_run_frame(fresh, &f.frame));
    MUST(strajnet_occupancy_at(g, fresh, &q, observed, occluded));
    expect(observed[0] >= 0 && observed[0] <= 1 && observed[1] == 0, "occupancy at the ego in [0, 1], 0 off the grid");
    q.waypoint = 8;
    EXPECT_ERROR(strajnet_occupancy_at(g, fresh, &q, observed, occluded), STRAJNET_ERROR_CONFIG, "waypoint 8 out of range");
    q.waypoint = 0;
    q.item = 1;
    EXPECT_ERROR(strajnet_occupancy_at(g, fresh, &q, observed, occluded), STRAJNET_ERROR_CONFIG, "batch item 1");
    q.item = 0;
    EXPECT_ERROR(strajnet_occupancy_at(g, fresh, &q, NULL, occluded), STRAJNET_ERROR_NULL, "`observed` is NULL (room for 2 values needed)");
    q.points = NULL;
    EXPECT_ERROR(strajnet_flow_at(g, fresh, &q, points), STRAJNET_ERROR_NULL, "query->points");
    strajnet_georef_free(g);
    f.frame.ego = 3;
    EXPECT_ERROR(strajnet_session_run_frame(fresh, &f.frame), STRAJNET_ERROR_FRAME, "frame `ego`");
}

static void tensor_sets(const char *golden) {
    StrajnetTensors *set = NULL, *back = NULL;
    MUST(strajnet_tensors_new(&set));
    float values[4] = {1, 2, 3, 4};
    StrajnetTensor t = {"a", STRAJNET_DTYPE_F32, 2, {2, 2}, values, 12};
    EXPECT_ERROR(strajnet_tensors_set(set, &t), STRAJNET_ERROR_TENSOR, "tensor `a`: buffer of 12 bytes");
    t.byte_len = sizeof values;
    MUST(strajnet_tensors_set(set, &t));
    values[0] = 99; /* the set holds a copy */
    MUST(strajnet_tensors_set_meta(set, "k", "v"));
    StrajnetTensor got;
    EXPECT_ERROR(strajnet_tensors_at(set, 1, &got), STRAJNET_ERROR_ARGUMENT, "index 1 out of range");
    EXPECT_ERROR(strajnet_tensors_get(set, "nope", &got), STRAJNET_ERROR_TENSOR, "tensor `nope`: missing from a new tensor set");
    EXPECT_ERROR(strajnet_tensors_remove(set, "nope"), STRAJNET_ERROR_TENSOR, "tensor `nope`");
    EXPECT_ERROR(strajnet_tensors_write(set, "/proc/strajnet/x.safetensors"), STRAJNET_ERROR_IO, "/proc/strajnet");
    char path[] = "/tmp/strajnet-misuse-XXXXXX.safetensors.gz";
    int fd = mkstemps(path, 15);
    if (fd < 0) exit(1);
    close(fd);
    MUST(strajnet_tensors_write(set, path));
    MUST(strajnet_tensors_open(path, &back));
    remove(path);
    const char *v = NULL, *none = "x";
    MUST(strajnet_tensors_get(back, "a", &got));
    MUST(strajnet_tensors_meta(back, "k", &v));
    MUST(strajnet_tensors_meta(back, "absent", &none));
    const float *f = got.data;
    expect(got.dtype == STRAJNET_DTYPE_F32 && got.rank == 2 && got.byte_len == 16 && f[0] == 1 && f[3] == 4 && !strcmp(v, "v") &&
               none == NULL,
           "a set written (gzip) and read back: values and metadata");
    strajnet_tensors_free(back);
    strajnet_tensors_free(set);
    char *readme = path_in(golden, "README.md");
    EXPECT_ERROR(strajnet_tensors_open(readme, &back), STRAJNET_ERROR_FORMAT, "not a valid safetensors file");
    free(readme);
}

/* The C name and shape of golden tensor `from`, as the metrics read it. */
static StrajnetTensor renamed(const StrajnetTensors *file, const char *from, const char *to, int pair) {
    StrajnetTensor t;
    MUST(strajnet_tensors_get(file, from, &t));
    t.name = to;
    t.rank = pair ? 5 : 4;
    size_t shape[5] = {1, 8, 256, 256, 2};
    memcpy(t.shape, shape, sizeof shape);
    return t;
}

/* Record 0's stored random predictions against its truth: the official values of metrics.json. */
static void metrics(const char *golden) {
    char *pred_path = path_in(golden, "scenes/metrics-0.safetensors.gz");
    char *truth_path = path_in(golden, "scenes/record-0-grids.safetensors.gz");
    StrajnetTensors *pred = NULL, *truth = NULL;
    MUST(strajnet_tensors_open(pred_path, &pred));
    MUST(strajnet_tensors_open(truth_path, &truth));
    StrajnetTensor t[7] = {
        renamed(pred, "pred/observed_occupancy", "output.observed_occupancy", 0),
        renamed(pred, "pred/occluded_occupancy", "output.occluded_occupancy", 0),
        renamed(pred, "pred/flow", "output.flow", 1),
        renamed(truth, "waypoints/vehicles/observed_occupancy", "truth.observed_occupancy", 0),
        renamed(truth, "waypoints/vehicles/occluded_occupancy", "truth.occluded_occupancy", 0),
        renamed(truth, "waypoints/vehicles/flow_origin_occupancy", "truth.flow_origin_occupancy", 0),
        renamed(truth, "waypoints/vehicles/flow", "truth.flow", 1),
    };
    /* tests/golden/scenes/metrics.json, records "0", case "random" (Waymo's official function). */
    const double official[STRAJNET_METRICS] = {0.8175233602523804, 0.6375774145126343, 0.5083495378494263,
                                               0.31023988127708435, 1.8771429061889648, 0.7721781730651855,
                                               0.5063533782958984};
    StrajnetSceneMetrics m;
    MUST(strajnet_scene_metrics(t, 7, 0, &m));
    int close = m.counts[0] == 8 && m.counts[1] == 8 && m.counts[2] == 8;
    for (size_t i = 0; i < STRAJNET_METRICS; i++) {
        const char *name;
        MUST(strajnet_metric_name(i, &name));
        printf("     %-36s %.7f (official %.7f)\n", name, m.values[i], official[i]);
        close &= fabs(m.values[i] - official[i]) <= 1e-5 * fmax(1, fabs(official[i]));
    }
    expect(close, "record 0's metrics equal the official values to 1e-5");
    EXPECT_ERROR(strajnet_scene_metrics(t, 7, 1, &m), STRAJNET_ERROR_ARGUMENT, "item 1 out of range");
    EXPECT_ERROR(strajnet_scene_metrics(t, 6, 0, &m), STRAJNET_ERROR_TENSOR, "tensor `truth.flow`: missing");
    StrajnetTensor short_flow[7];
    memcpy(short_flow, t, sizeof t);
    short_flow[6].byte_len /= 2;
    EXPECT_ERROR(strajnet_scene_metrics(short_flow, 7, 0, &m), STRAJNET_ERROR_TENSOR, "tensor `truth.flow`: buffer of");
    float *logits_not_probabilities = malloc(t[0].byte_len);
    if (!logits_not_probabilities) exit(1);
    memcpy(logits_not_probabilities, t[0].data, t[0].byte_len);
    logits_not_probabilities[5] = 3.5f;
    short_flow[6] = t[6];
    short_flow[0].data = logits_not_probabilities;
    EXPECT_ERROR(strajnet_scene_metrics(short_flow, 7, 0, &m), STRAJNET_ERROR_TENSOR,
                 "tensor `output.observed_occupancy`: value 3.5 at flat index 5 is not a probability");
    free(logits_not_probabilities);
    strajnet_tensors_free(pred);
    strajnet_tensors_free(truth);
    free(pred_path);
    free(truth_path);
}

int main(int argc, char **argv) {
    /* --no-model: everything but loading a model and running it (for valgrind, under which a
       forward pass takes many minutes). */
    int no_model = argc > 1 && !strcmp(argv[1], "--no-model");
    const char *golden = argc > 1 + no_model ? argv[1 + no_model] : "tests/golden";
    basics();
    null_arguments();
    bad_options(!no_model);
    bad_frames();
    frames_and_georef();
    tensor_sets(golden);
    metrics(golden);
    if (no_model) {
        printf("misuse: %d passed, %d failed\n", passed, failed);
        return failed ? 1 : 0;
    }

    StrajnetModel *model = load_cpu_model();
    model_figures(model);
    char *case2 = path_in(golden, "case-2.safetensors.gz");
    StrajnetTensors *inputs = NULL;
    MUST(strajnet_tensors_open(case2, &inputs));
    StrajnetSession *session = NULL, *other = NULL;
    MUST(strajnet_session_new(model, &session));
    MUST(strajnet_session_new(model, &other));
    size_t bytes = 0;
    float *reference = forward_passes(session, inputs, &bytes);
    frame_queries(other);
    threads_with_own_sessions(model, inputs, reference, bytes);

    /* The session keeps the model alive: freeing the model handle first is allowed. */
    strajnet_model_free(model);
    MUST(strajnet_session_run_tensors(session, inputs));
    size_t n = 0;
    float *after = copy_logits(session, &n);
    expect(n == bytes && memcmp(after, reference, bytes) == 0, "a session outlives its freed model, same logits");
    free(after);
    two_threads_on_one_session(session, inputs);

    strajnet_session_free(other);
    strajnet_session_free(session);
    strajnet_tensors_free(inputs);
    free(reference);
    free(case2);
    printf("misuse: %d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
