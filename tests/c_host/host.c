/* A small FMI co-simulation master in C: crtube's plant and controller FMUs in closed loop,
 * loaded with dlopen, no Python in the process (tests/test_controller_fmu_export.py compiles it with
 * the system C compiler against the FMI headers of the installed fmpy).
 *
 *   host FMI_VERSION PLANT_DIR PLANT_TOKEN CONTROLLER_DIR CONTROLLER_TOKEN loop H STEPS EVERY
 *       the closed loop from t = 0 over STEPS steps of H; prints t, theta1, theta2, omega1,
 *       omega2, tau1, tau2 every EVERY steps (%.17g), master order at t_k: read theta_k from the
 *       plant, set it on the controller, read tau_k, set it on the plant, step the plant, step
 *       the controller (crtube's sampled loop)
 *   host ... two H STEPS
 *       two closed loops (the second with theta1(0) = 0.05 and controller Tp = 0.3) alone, then
 *       side by side in one process, instances created and freed interleaved; exits 0 and prints
 *       "two: ok" if each loop side by side is bit for bit the loop alone
 *
 * FMU_DIR is an extracted FMU. Exit status 0 on success, 1 on any FMI error (logged to stderr).
 */
#define _DEFAULT_SOURCE /* realpath */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

static int fmi_version;

/* ---- loading ----------------------------------------------------------------------------- */

typedef struct {
    void *lib;
    char name[64], token[128], resources[4200];
    /* FMI 2.0 */
    fmi2InstantiateTYPE *instantiate2;
    fmi2SetupExperimentTYPE *setup2;
    fmi2EnterInitializationModeTYPE *enter_init2;
    fmi2ExitInitializationModeTYPE *exit_init2;
    fmi2SetRealTYPE *set_real2;
    fmi2GetRealTYPE *get_real2;
    fmi2DoStepTYPE *do_step2;
    fmi2TerminateTYPE *terminate2;
    fmi2FreeInstanceTYPE *free2;
    /* FMI 3.0 */
    fmi3InstantiateCoSimulationTYPE *instantiate3;
    fmi3EnterInitializationModeTYPE *enter_init3;
    fmi3ExitInitializationModeTYPE *exit_init3;
    fmi3SetFloat64TYPE *set_real3;
    fmi3GetFloat64TYPE *get_real3;
    fmi3DoStepTYPE *do_step3;
    fmi3TerminateTYPE *terminate3;
    fmi3FreeInstanceTYPE *free3;
} Fmu;

static void *symbol(Fmu *f, const char *name) {
    void *p = dlsym(f->lib, name);
    if (!p) {
        fprintf(stderr, "host: %s has no %s\n", f->name, name);
        exit(1);
    }
    return p;
}

static void load(Fmu *f, const char *where, const char *token) {
    char path[4200], dir[4096];
    if (!realpath(where, dir)) {
        fprintf(stderr, "host: no folder %s\n", where);
        exit(1);
    }
    const char *platform = fmi_version == 2 ? "linux64" : "x86_64-linux";
    snprintf(f->token, sizeof f->token, "%s", token);
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    /* the model identifier: the one binary in binaries/<platform>/ is named after it */
    FILE *md = fopen(path, "r");
    if (!md) {
        fprintf(stderr, "host: cannot read %s\n", path);
        exit(1);
    }
    char line[4096], *found = NULL;
    while (!found && fgets(line, sizeof line, md)) found = strstr(line, "modelIdentifier=\"");
    fclose(md);
    if (!found) {
        fprintf(stderr, "host: no modelIdentifier in %s\n", path);
        exit(1);
    }
    found += strlen("modelIdentifier=\"");
    *strchr(found, '"') = '\0';
    snprintf(f->name, sizeof f->name, "%s", found);
    snprintf(path, sizeof path, "%s/binaries/%s/%s.so", dir, platform, f->name);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        fprintf(stderr, "host: %s\n", dlerror());
        exit(1);
    }
    if (fmi_version == 2) {
        /* fmuResourceLocation: a file URI; the path's unusual characters percent-encoded */
        char *out = f->resources + sprintf(f->resources, "file://");
        snprintf(path, sizeof path, "%s/resources", dir);
        for (const char *p = path; *p && out < f->resources + sizeof f->resources - 4; p++)
            if (strchr("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789/._-~", *p)) *out++ = *p;
            else out += sprintf(out, "%%%02X", (unsigned char)*p);
        *out = '\0';
        f->instantiate2 = (fmi2InstantiateTYPE *)symbol(f, "fmi2Instantiate");
        f->setup2 = (fmi2SetupExperimentTYPE *)symbol(f, "fmi2SetupExperiment");
        f->enter_init2 = (fmi2EnterInitializationModeTYPE *)symbol(f, "fmi2EnterInitializationMode");
        f->exit_init2 = (fmi2ExitInitializationModeTYPE *)symbol(f, "fmi2ExitInitializationMode");
        f->set_real2 = (fmi2SetRealTYPE *)symbol(f, "fmi2SetReal");
        f->get_real2 = (fmi2GetRealTYPE *)symbol(f, "fmi2GetReal");
        f->do_step2 = (fmi2DoStepTYPE *)symbol(f, "fmi2DoStep");
        f->terminate2 = (fmi2TerminateTYPE *)symbol(f, "fmi2Terminate");
        f->free2 = (fmi2FreeInstanceTYPE *)symbol(f, "fmi2FreeInstance");
    } else {
        snprintf(f->resources, sizeof f->resources, "%s/resources/", dir);
        f->instantiate3 = (fmi3InstantiateCoSimulationTYPE *)symbol(f, "fmi3InstantiateCoSimulation");
        f->enter_init3 = (fmi3EnterInitializationModeTYPE *)symbol(f, "fmi3EnterInitializationMode");
        f->exit_init3 = (fmi3ExitInitializationModeTYPE *)symbol(f, "fmi3ExitInitializationMode");
        f->set_real3 = (fmi3SetFloat64TYPE *)symbol(f, "fmi3SetFloat64");
        f->get_real3 = (fmi3GetFloat64TYPE *)symbol(f, "fmi3GetFloat64");
        f->do_step3 = (fmi3DoStepTYPE *)symbol(f, "fmi3DoStep");
        f->terminate3 = (fmi3TerminateTYPE *)symbol(f, "fmi3Terminate");
        f->free3 = (fmi3FreeInstanceTYPE *)symbol(f, "fmi3FreeInstance");
    }
}

/* ---- the calls, in either version -------------------------------------------------------- */

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                    fmi2String message, ...) {
    (void)env;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s] %s (status %d): ", name, category, (int)status);
    vfprintf(stderr, message, ap);
    fputc('\n', stderr);
    va_end(ap);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    fprintf(stderr, "%s (status %d): %s\n", category, (int)status, message);
}

static const fmi2CallbackFunctions CALLBACKS = {logger2, calloc, free, NULL, NULL};

static void check(int status, const char *what) {
    if (status > 1) { /* above fmi2Warning / fmi3Warning */
        fprintf(stderr, "host: %s returned status %d\n", what, status);
        exit(1);
    }
}

static void *instantiate(Fmu *f, const char *name) {
    void *c = fmi_version == 2
                  ? (void *)f->instantiate2(name, fmi2CoSimulation, f->token, f->resources, &CALLBACKS, fmi2False,
                                            fmi2True)
                  : (void *)f->instantiate3(name, f->token, f->resources, fmi3False, fmi3True, fmi3False, fmi3False,
                                            NULL, 0, NULL, logger3, NULL);
    if (!c) {
        fprintf(stderr, "host: instantiating %s failed\n", f->name);
        exit(1);
    }
    if (fmi_version == 2) {
        check(f->setup2(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "SetupExperiment");
        check(f->enter_init2(c), "EnterInitializationMode");
    } else {
        check(f->enter_init3(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), "EnterInitializationMode");
    }
    return c;
}

static void set_reals(Fmu *f, void *c, const unsigned *vr, size_t n, const double *x) {
    check(fmi_version == 2 ? f->set_real2(c, vr, n, x) : f->set_real3(c, vr, n, x, n), "SetReal");
}

static void get_reals(Fmu *f, void *c, const unsigned *vr, size_t n, double *x) {
    check(fmi_version == 2 ? f->get_real2(c, vr, n, x) : f->get_real3(c, vr, n, x, n), "GetReal");
}

static void exit_init(Fmu *f, void *c) {
    check(fmi_version == 2 ? f->exit_init2(c) : f->exit_init3(c), "ExitInitializationMode");
}

static void do_step(Fmu *f, void *c, double t, double h) {
    if (fmi_version == 2) {
        check(f->do_step2(c, t, h, fmi2True), "DoStep");
    } else {
        fmi3Boolean event, terminate, early;
        fmi3Float64 last;
        check(f->do_step3(c, t, h, fmi3True, &event, &terminate, &early, &last), "DoStep");
    }
}

static void release(Fmu *f, void *c) {
    if (fmi_version == 2) {
        check(f->terminate2(c), "Terminate");
        f->free2(c);
    } else {
        check(f->terminate3(c), "Terminate");
        f->free3(c);
    }
}

/* ---- the closed loop --------------------------------------------------------------------- */

/* Value references: the plant's (crtube/fmu/variables.py) and the controller's
 * (controller/fmu_native.py) inputs and outputs have the same names; looked up in the XML. */
static unsigned lookup(const char *dir, const char *var) {
    char path[4200], line[4096], pattern[128];
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    snprintf(pattern, sizeof pattern, "name=\"%s\"", var);
    FILE *md = fopen(path, "r");
    unsigned vr = 0;
    int found = 0;
    while (md && !found && fgets(line, sizeof line, md)) {
        char *at = strstr(line, pattern), *ref = at ? strstr(line, "valueReference=\"") : NULL;
        if (ref) found = sscanf(ref, "valueReference=\"%u\"", &vr) == 1;
    }
    if (md) fclose(md);
    if (!found) {
        fprintf(stderr, "host: no variable %s in %s\n", var, path);
        exit(1);
    }
    return vr;
}

typedef struct {
    Fmu *plant, *ctl;
    void *p, *c;
    unsigned p_states[4], p_tau[2], p_max_step, c_states[4], c_tau[2], c_Tp;
    long k;
} Loop;

static const char *const STATES[4] = {"theta1", "theta2", "omega1", "omega2"};

static void references(Loop *l, const char *plant_dir, const char *ctl_dir) {
    for (int j = 0; j < 4; j++) {
        l->p_states[j] = lookup(plant_dir, STATES[j]);
        l->c_states[j] = lookup(ctl_dir, STATES[j]);
    }
    l->p_tau[0] = lookup(plant_dir, "tau1"), l->p_tau[1] = lookup(plant_dir, "tau2");
    l->c_tau[0] = lookup(ctl_dir, "tau1"), l->c_tau[1] = lookup(ctl_dir, "tau2");
    l->p_max_step = lookup(plant_dir, "max_step");
    l->c_Tp = lookup(ctl_dir, "Tp");
}

/* Both instances through initialization: the plant's sub-step h, theta1(0) and the controller's
 * Tp (0: leave the start values); the controller decides its tube on the plant's start state. */
static void start(Loop *l, const char *tag, double h, double theta1, double Tp) {
    char name[64];
    snprintf(name, sizeof name, "plant%s", tag);
    l->p = instantiate(l->plant, name);
    set_reals(l->plant, l->p, &l->p_max_step, 1, &h);
    if (theta1 != 0.0) set_reals(l->plant, l->p, &l->p_states[0], 1, &theta1);
    exit_init(l->plant, l->p);
    snprintf(name, sizeof name, "controller%s", tag);
    l->c = instantiate(l->ctl, name);
    double x[4];
    get_reals(l->plant, l->p, l->p_states, 4, x);
    set_reals(l->ctl, l->c, l->c_states, 4, x);
    if (Tp != 0.0) set_reals(l->ctl, l->c, &l->c_Tp, 1, &Tp);
    exit_init(l->ctl, l->c);
    l->k = 0;
}

/* Communication point t_k: theta_k to the controller, tau_k to the plant, both step. With
 * row, the sample (t, x, tau) before the step. Returns 0 after the last point. */
static void point(Loop *l, double h, double *row, int last) {
    double t = l->k * h, x[4], tau[2];
    get_reals(l->plant, l->p, l->p_states, 4, x);
    set_reals(l->ctl, l->c, l->c_states, 4, x);
    get_reals(l->ctl, l->c, l->c_tau, 2, tau);
    if (row) {
        row[0] = t;
        memcpy(row + 1, x, sizeof x);
        memcpy(row + 5, tau, sizeof tau);
    }
    if (last) return;
    set_reals(l->plant, l->p, l->p_tau, 2, tau);
    do_step(l->plant, l->p, t, h);
    do_step(l->ctl, l->c, t, h);
    l->k++;
}

static void stop(Loop *l) {
    release(l->ctl, l->c);
    release(l->plant, l->p);
}

static int run_loop(Fmu *plant, Fmu *ctl, const char *plant_dir, const char *ctl_dir, double h, long steps,
                    long every) {
    Loop l = {plant, ctl, NULL, NULL, {0}, {0}, 0, {0}, {0}, 0, 0};
    references(&l, plant_dir, ctl_dir);
    start(&l, "", h, 0.0, 0.0);
    double row[7];
    for (long k = 0; k <= steps; k++) {
        point(&l, h, k % every == 0 ? row : NULL, k == steps);
        if (k % every == 0)
            printf("%.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", row[0], row[1], row[2], row[3], row[4], row[5],
                   row[6]);
    }
    stop(&l);
    return 0;
}

static int run_two(Fmu *plant, Fmu *ctl, const char *plant_dir, const char *ctl_dir, double h, long steps) {
    static double solo[2][7], both[2][7];
    Loop a = {plant, ctl, NULL, NULL, {0}, {0}, 0, {0}, {0}, 0, 0}, b = a;
    references(&a, plant_dir, ctl_dir);
    references(&b, plant_dir, ctl_dir);
    double *rows = malloc(sizeof(double) * 7 * 2 * (size_t)(steps + 1));
    if (!rows) return 1;
    /* alone: a, then b */
    start(&a, "a", h, 0.0, 0.0);
    for (long k = 0; k <= steps; k++) point(&a, h, rows + 7 * k, k == steps);
    stop(&a);
    start(&b, "b", h, 0.05, 0.3);
    for (long k = 0; k <= steps; k++) point(&b, h, rows + 7 * (steps + 1 + k), k == steps);
    stop(&b);
    /* side by side: both alive, stepped in turn; b's controller made before a's plant is freed */
    start(&a, "a", h, 0.0, 0.0);
    start(&b, "b", h, 0.05, 0.3);
    int same = 1;
    for (long k = 0; k <= steps; k++) {
        point(&a, h, both[0], k == steps);
        point(&b, h, both[1], k == steps);
        memcpy(solo[0], rows + 7 * k, sizeof solo[0]);
        memcpy(solo[1], rows + 7 * (steps + 1 + k), sizeof solo[1]);
        same &= memcmp(solo, both, sizeof solo) == 0;
    }
    stop(&a);
    stop(&b);
    free(rows);
    if (!same || memcmp(solo[0], solo[1], sizeof solo[0]) == 0) {
        fprintf(stderr, "host: the loops side by side differ from the loops alone (or the two are the same)\n");
        return 1;
    }
    printf("two: ok\n");
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 9) {
        fprintf(stderr, "usage: host 2|3 PLANT_DIR PLANT_TOKEN CONTROLLER_DIR CONTROLLER_TOKEN loop H STEPS EVERY\n"
                        "       host 2|3 PLANT_DIR PLANT_TOKEN CONTROLLER_DIR CONTROLLER_TOKEN two H STEPS\n");
        return 2;
    }
    fmi_version = atoi(argv[1]);
    if (fmi_version != 2 && fmi_version != 3) return 2;
    static Fmu plant, ctl;
    load(&plant, argv[2], argv[3]);
    load(&ctl, argv[4], argv[5]);
    double h = strtod(argv[7], NULL);
    long steps = strtol(argv[8], NULL, 10);
    int rc = 2;
    if (strcmp(argv[6], "loop") == 0 && argc == 10 && steps >= 0 && strtol(argv[9], NULL, 10) > 0)
        rc = run_loop(&plant, &ctl, argv[2], argv[4], h, steps, strtol(argv[9], NULL, 10));
    else if (strcmp(argv[6], "two") == 0 && argc == 9 && steps > 0)
        rc = run_two(&plant, &ctl, argv[2], argv[4], h, steps);
    dlclose(ctl.lib);
    dlclose(plant.lib);
    return rc;
}
