/* Oscillator2: mass 2 and the coupling spring-damper between the masses.
 *   F = c12 (x2 - x1) + d12 (v2 - v1)
 *   x2' = v2,  v2' = (-c2 x2 - d2 v2 - F) / m2   [m, m/s, N, kg, N/m, N s/m] */
#include "model.h"

enum { X2, DER_X2, V2, DER_V2, X1, V1, F, M2, C2, D2, C12, D12, X2_0, V2_0, N_REALS };

static const double start[N_REALS] = {
    [X1] = 0.0, [V1] = 0.0, [M2] = 1.0, [C2] = 10.0, [D2] = 0.1, [C12] = 100.0, [D12] = 1.0,
    [X2_0] = 0.0, [V2_0] = 0.0,
};

static const enum Kind kind[N_REALS] = {
    [X2] = KIND_STATE, [DER_X2] = KIND_CALCULATED, [V2] = KIND_STATE, [DER_V2] = KIND_CALCULATED,
    [X1] = KIND_INPUT, [V1] = KIND_INPUT, [F] = KIND_CALCULATED,
    [M2] = KIND_PARAMETER, [C2] = KIND_PARAMETER, [D2] = KIND_PARAMETER, [C12] = KIND_PARAMETER,
    [D12] = KIND_PARAMETER, [X2_0] = KIND_PARAMETER, [V2_0] = KIND_PARAMETER,
};

static const unsigned state[] = {X2, V2}, derivative[] = {DER_X2, DER_V2}, initial[] = {X2_0, V2_0};

static void evaluate(double *r)
{
    r[F] = r[C12] * (r[X2] - r[X1]) + r[D12] * (r[V2] - r[V1]);
    r[DER_X2] = r[V2];
    r[DER_V2] = (-r[C2] * r[X2] - r[D2] * r[V2] - r[F]) / r[M2];
}

static const char *check(const double *r)
{
    return r[M2] > 0.0 ? NULL : "m2 must be > 0 kg";
}

const Model MODEL = {N_REALS, start, kind, 2, state, derivative, initial, evaluate, check};
