/* What a model of this folder gives the shared FMI 2.0 code (fmi2_common.c).
 *
 * A model keeps every Real variable in one array indexed by value reference; `evaluate`
 * computes the derivatives and calculated outputs from the states, inputs and parameters
 * in place. SI units throughout. */
#ifndef BRIDGELIFT_MODEL_H
#define BRIDGELIFT_MODEL_H

#include <stddef.h>

/* What a value reference is, for fmi2SetReal's checks. */
enum Kind { KIND_PARAMETER, KIND_INPUT, KIND_STATE, KIND_CALCULATED };

typedef struct {
    size_t n_reals;
    const double *start;          /* start value per value reference (0 for calculated ones) */
    const enum Kind *kind;        /* kind per value reference */
    size_t n_states;
    const unsigned *state;        /* value reference of each continuous state */
    const unsigned *derivative;   /* value reference of its derivative */
    const unsigned *initial;      /* value reference of the parameter giving its initial value */
    void (*evaluate)(double *r);
    const char *(*check)(const double *r);  /* why the parameters cannot be used, or NULL */
} Model;

/* Defined by each model's source file. */
extern const Model MODEL;

#endif
