/* The speed of light of a closed-loop step: the all-C loop (all_c_loop.c) with crtube's plant
 * physics (fmu/c/robot.c), its C control law and reference (controller/c) in ONE translation
 * unit, so the compiler inlines across all of them, with nothing else in the loop: no FMI call,
 * no metrics, no record, no monitor kept, no disturbance, no check of the clock. The sources are
 * included, not copied. benchmarks/step_cost.py compiles this with -O2 (the FMU's own build:
 * -O3, file by file) and calls its crtube_all_c_loop through ctypes; the fast path runs the same
 * law and plant and ends in the same state.
 */
#include "robot.c"
#include "ctl_law.c"
#include "ctl_reference.c"
#include "all_c_loop.c"
