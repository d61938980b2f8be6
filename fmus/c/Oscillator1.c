/* Oscillator1: mass 1 of the two-mass oscillator, driven by the coupling force F.
 *   x1' = v1,  v1' = (-c1 x1 - d1 v1 + F) / m1   [m, m/s, N, kg, N/m, N s/m] */
#include "model.h"

enum { X1, DER_X1, V1, DER_V1, F, M1, C1, D1, X1_0, V1_0, N_REALS };

static const double start[N_REALS] = {
    [F] = 0.0, [M1] = 1.0, [C1] = 10.0, [D1] = 0.1, [X1_0] = 0.1, [V1_0] = 0.0,
};

static const enum Kind kind[N_REALS] = {
    [X1] = KIND_STATE, [DER_X1] = KIND_CALCULATED, [V1] = KIND_STATE, [DER_V1] = KIND_CALCULATED,
    [F] = KIND_INPUT, [M1] = KIND_PARAMETER, [C1] = KIND_PARAMETER, [D1] = KIND_PARAMETER,
    [X1_0] = KIND_PARAMETER, [V1_0] = KIND_PARAMETER,
};

static const unsigned state[] = {X1, V1}, derivative[] = {DER_X1, DER_V1}, initial[] = {X1_0, V1_0};

static void evaluate(double *r)
{
    r[DER_X1] = r[V1];
    r[DER_V1] = (-r[C1] * r[X1] - r[D1] * r[V1] + r[F]) / r[M1];
}

static const char *check(const double *r)
{
    return r[M1] > 0.0 ? NULL : "m1 must be > 0 kg";
}

const Model MODEL = {N_REALS, start, kind, 2, state, derivative, initial, evaluate, check};
