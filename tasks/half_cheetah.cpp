// HalfCheetah's control step for many MuJoCo models in one call (tasks/batch.py).
//
// For each live environment: its action row into ctrl, the root's x before the step,
// dm_control's legacy step (mj_step2, nstep - 1 mj_step, mj_step1: tasks/half_cheetah.py's
// Physics.step) through MuJoCo's own functions, the warning counters compared, and the
// observation's numbers copied out. The same functions on the same data in the same order as
// one environment's step, so the same numbers (tested); only the Python between them is gone.
#include <cstdint>

extern "C" {

typedef void (*MjStep)(const void *, void *);

// functions[]: mj_step, mj_step1, mj_step2. envs[N_ENV * k ...]: environment k's addresses.
enum { STEP, STEP1, STEP2 };
enum { MODEL, DATA, CTRL, QPOS, QVEL, SENSORDATA, WARNINGS, N_ENV };
// sizes[]: the model's and the observation's; VELOCITY and COM index sensordata; GYM: the
// gym convention (observation qpos[1:], qvel; progress the root's x) rather than rllab's.
enum { NQ, NV, NU, NSTEP, N_WARNINGS, WARNING_STRIDE, VELOCITY, COM, GYM, OBSERVATION };

// Writes x_before[k], progress[k] (the root's x after the step for gym, the torso subtree's
// forward velocity for rllab), state + OBSERVATION k (qpos[1:], qvel, for rllab the torso
// subtree's centre of mass) and the warning counters before the step into before +
// N_WARNINGS k; returns how many environments' counters rose (warned[k] set for each).
int dd_cheetahs_step(int count, const uintptr_t *functions, const uintptr_t *envs, const unsigned char *live,
                     const long *sizes, const double *actions, double *x_before, double *progress, double *state,
                     int *before, unsigned char *warned) {
  const long nq = sizes[NQ], nv = sizes[NV], nu = sizes[NU], nw = sizes[N_WARNINGS], stride = sizes[WARNING_STRIDE];
  int risen = 0;
  for (int k = 0; k < count; ++k) {
    if (!live[k]) continue;
    const uintptr_t *e = envs + N_ENV * k;
    const void *model = (const void *)e[MODEL];
    void *data = (void *)e[DATA];
    double *ctrl = (double *)e[CTRL];
    const double *qpos = (const double *)e[QPOS], *qvel = (const double *)e[QVEL];
    const double *sensordata = (const double *)e[SENSORDATA];
    const int *warnings = (const int *)e[WARNINGS];
    for (long i = 0; i < nu; ++i) ctrl[i] = actions[nu * k + i];
    x_before[k] = qpos[0];
    for (long w = 0; w < nw; ++w) before[nw * k + w] = warnings[stride * w];
    ((MjStep)functions[STEP2])(model, data);
    for (long i = 1; i < sizes[NSTEP]; ++i) ((MjStep)functions[STEP])(model, data);
    ((MjStep)functions[STEP1])(model, data);
    warned[k] = 0;
    for (long w = 0; w < nw; ++w) warned[k] |= warnings[stride * w] != before[nw * k + w];
    risen += warned[k];
    progress[k] = sizes[GYM] ? qpos[0] : sensordata[sizes[VELOCITY]];
    double *row = state + sizes[OBSERVATION] * k;
    for (long i = 1; i < nq; ++i) *row++ = qpos[i];
    for (long i = 0; i < nv; ++i) *row++ = qvel[i];
    if (!sizes[GYM])
      for (long i = 0; i < 3; ++i) *row++ = sensordata[sizes[COM] + i];
  }
  return risen;
}

}  // extern "C"
