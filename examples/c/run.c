/*
 * run: one forward pass of strajnet from C, on a safetensors input file, writing the outputs
 * as `strajnet run` writes them (output.logits and the derived probabilities and flow).
 *
 *   run --input IN [--output OUT] [--weights W] [--preset paper|challenge] [--seed S]
 *       [--backend cpu|gpu|auto] [--repeat N]
 *
 * Without --weights, the deterministic weights of --seed (default 1), as `strajnet run`. With
 * --repeat N, N timed runs after one warm-up run, and the median on stdout.
 */
/* clock_gettime: POSIX beyond C11. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "strajnet.h"

struct args {
    const char *input, *output, *weights;
    StrajnetPreset preset;
    StrajnetBackend backend;
    uint64_t seed;
    int repeat;
};

static int usage(const char *why) {
    fprintf(stderr,
            "run: %s\nusage: run --input IN [--output OUT] [--weights W] [--preset paper|challenge] "
            "[--seed S] [--backend cpu|gpu|auto] [--repeat N]\n",
            why);
    return 2;
}

/* Parse the flags into *a; 0 on success, else the exit status. */
static int parse(int argc, char **argv, struct args *a) {
    *a = (struct args){NULL, "out/output.safetensors", NULL, STRAJNET_PRESET_AUTO, STRAJNET_BACKEND_AUTO, 1, 1};
    for (int i = 1; i < argc; i++) {
        const char *flag = argv[i], *value = i + 1 < argc ? argv[i + 1] : NULL;
        if (value == NULL) return usage("a flag without its value");
        i++;
        if (!strcmp(flag, "--input")) a->input = value;
        else if (!strcmp(flag, "--output") || !strcmp(flag, "-o")) a->output = value;
        else if (!strcmp(flag, "--weights")) a->weights = value;
        else if (!strcmp(flag, "--seed")) a->seed = strtoull(value, NULL, 10);
        else if (!strcmp(flag, "--repeat")) a->repeat = atoi(value) > 0 ? atoi(value) : 1;
        else if (!strcmp(flag, "--preset")) {
            if (!strcmp(value, "paper")) a->preset = STRAJNET_PRESET_PAPER;
            else if (!strcmp(value, "challenge")) a->preset = STRAJNET_PRESET_CHALLENGE;
            else return usage("--preset is paper or challenge");
        } else if (!strcmp(flag, "--backend")) {
            if (!strcmp(value, "cpu")) a->backend = STRAJNET_BACKEND_CPU;
            else if (!strcmp(value, "gpu")) a->backend = STRAJNET_BACKEND_GPU;
            else if (!strcmp(value, "auto")) a->backend = STRAJNET_BACKEND_AUTO;
            else return usage("--backend is cpu, gpu or auto");
        } else return usage("unknown flag");
    }
    return a->input ? 0 : usage("--input is required");
}

static double now_ms(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

static int by_value(const void *x, const void *y) {
    double a = *(const double *)x, b = *(const double *)y;
    return (a > b) - (a < b);
}

/* On failure: report the call and the library's message, and leave through `done`. */
#define CHECK(call)                                                                                     \
    do {                                                                                                \
        StrajnetStatus status_ = (call);                                                                \
        if (status_ != STRAJNET_OK) {                                                                   \
            fprintf(stderr, "run: %s: %s [%s]\n", #call, strajnet_last_error(), strajnet_status_name(status_)); \
            goto done;                                                                                  \
        }                                                                                               \
    } while (0)

int main(int argc, char **argv) {
    struct args a;
    int exit_code = parse(argc, argv, &a);
    if (exit_code) return exit_code;
    exit_code = 1;

    StrajnetTensors *inputs = NULL, *outputs = NULL;
    StrajnetModel *model = NULL;
    StrajnetSession *session = NULL;
    double *times = calloc((size_t)a.repeat, sizeof *times);
    if (!times) return 1;

    CHECK(strajnet_tensors_open(a.input, &inputs));
    StrajnetModelOptions options;
    CHECK(strajnet_model_options_default(&options));
    options.weights = a.weights;
    options.seed = a.seed;
    options.preset = a.preset;
    options.backend = a.backend;
    /* The input's grid chooses (or checks) the preset, as in `strajnet run`. */
    StrajnetTensor ogm;
    CHECK(strajnet_tensors_get(inputs, "input.ogm", &ogm));
    options.input_grid = ogm.rank > 1 ? ogm.shape[1] : 0;
    CHECK(strajnet_model_load(&options, &model));

    StrajnetModelInfo info;
    CHECK(strajnet_model_info(model, &info));
    fprintf(stderr, "run: preset %s, %zu parameters, weights: %s, backend: %s\n",
            info.preset == STRAJNET_PRESET_PAPER ? "paper" : "challenge", info.parameters, info.weights, info.device);
    for (size_t i = 0; i < info.note_count; i++) {
        const char *note;
        CHECK(strajnet_model_note(model, i, &note));
        fprintf(stderr, "note: %s\n", note);
    }

    CHECK(strajnet_session_new(model, &session));
    if (a.repeat > 1) CHECK(strajnet_session_run_tensors(session, inputs)); /* warm-up */
    for (int i = 0; i < a.repeat; i++) {
        double t0 = now_ms();
        CHECK(strajnet_session_run_tensors(session, inputs));
        times[i] = now_ms() - t0;
    }
    qsort(times, (size_t)a.repeat, sizeof *times, by_value);
    printf("forward pass: median %.1f ms over %d run(s) (%s)\n", times[a.repeat / 2], a.repeat, info.device);

    CHECK(strajnet_session_outputs(session, &outputs));
    CHECK(strajnet_tensors_set_meta(outputs, "weights", info.weights));
    CHECK(strajnet_tensors_set_meta(outputs, "input", a.input));
    CHECK(strajnet_tensors_write(outputs, a.output));
    printf("wrote %s\n", a.output);
    exit_code = 0;

done:
    strajnet_tensors_free(outputs);
    strajnet_session_free(session);
    strajnet_model_free(model);
    strajnet_tensors_free(inputs);
    free(times);
    return exit_code;
}
