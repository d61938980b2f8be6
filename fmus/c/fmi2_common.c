/* The FMI 2.0 functions, Model Exchange and Co-Simulation, shared by the models of this
 * folder (model.h). Written for bridgelift; times in s, values in SI units.
 *
 * Co-Simulation integrates with classic fixed-step RK4 inside fmi2DoStep, the inputs held
 * over the step, at an internal step of at most MAX_INTERNAL_STEP. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

#ifndef MODEL_GUID
#error "compile with -DMODEL_GUID=\"{...}\", the guid of the modelDescription.xml"
#endif

#define MAX_INTERNAL_STEP 1e-3

typedef enum { INSTANTIATED, INITIALIZATION, EVENT, CONTINUOUS, STEP, TERMINATED, ERROR } Mode;

typedef struct {
    double *r;
    double time;
    Mode mode;
    fmi2Type type;
    char *name;
    const fmi2CallbackFunctions *cb;
    int logging;
} Component;

/* What fmi2GetFMUstate saves: a copy of everything that changes. */
typedef struct {
    double time;
    Mode mode;
    double r[];
} State;

static fmi2Status fail(Component *c, const char *fmt, ...)
{
    char message[512];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    if (c->cb && c->cb->logger)
        c->cb->logger(c->cb->componentEnvironment, c->name, fmi2Error, "logStatusError", "%s", message);
    return fmi2Error;
}

/* Derivatives and calculated outputs of the current values; before initialization ends the
 * states are their initial-value parameters. */
static void update(Component *c)
{
    if (c->mode == INSTANTIATED || c->mode == INITIALIZATION)
        for (size_t i = 0; i < MODEL.n_states; i++)
            c->r[MODEL.state[i]] = c->r[MODEL.initial[i]];
    MODEL.evaluate(c->r);
}

static int bad_vr(Component *c, const char *function, fmi2ValueReference vr)
{
    if (vr < MODEL.n_reals)
        return 0;
    fail(c, "%s: value reference %u is not a Real of this model (0..%u)", function, vr,
         (unsigned)MODEL.n_reals - 1);
    return 1;
}

/* ------------------------------------------------------------------ common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[])
{
    (void)n; (void)categories;
    ((Component *)c)->logging = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)resourceLocation; (void)visible;
    Component probe = {.name = (char *)(instanceName ? instanceName : "?"), .cb = functions};
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        fail(&probe, "fmi2Instantiate: guid %s does not match this binary's %s", fmuGUID ? fmuGUID : "(null)",
             MODEL_GUID);
        return NULL;
    }
    Component *c = calloc(1, sizeof *c);
    if (!c)
        return NULL;
    c->r = malloc(MODEL.n_reals * sizeof *c->r);
    size_t length = strlen(probe.name) + 1;
    c->name = malloc(length);
    if (!c->r || !c->name) {
        free(c->r); free(c->name); free(c);
        return NULL;
    }
    memcpy(c->name, probe.name, length);
    memcpy(c->r, MODEL.start, MODEL.n_reals * sizeof *c->r);
    c->type = fmuType;
    c->cb = functions;
    c->logging = loggingOn;
    c->mode = INSTANTIATED;
    return c;
}

void fmi2FreeInstance(fmi2Component c)
{
    Component *comp = c;
    if (!comp)
        return;
    free(comp->r);
    free(comp->name);
    free(comp);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    Component *comp = c;
    if (comp->mode != INSTANTIATED)
        return fail(comp, "fmi2SetupExperiment: only allowed after fmi2Instantiate");
    comp->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Component *comp = c;
    if (comp->mode != INSTANTIATED)
        return fail(comp, "fmi2EnterInitializationMode: only allowed after fmi2Instantiate");
    comp->mode = INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Component *comp = c;
    if (comp->mode != INITIALIZATION)
        return fail(comp, "fmi2ExitInitializationMode: not in initialization mode");
    const char *problem = MODEL.check(comp->r);
    if (problem)
        return fail(comp, "fmi2ExitInitializationMode: %s", problem);
    update(comp);
    comp->mode = comp->type == fmi2ModelExchange ? EVENT : STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    ((Component *)c)->mode = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Component *comp = c;
    memcpy(comp->r, MODEL.start, MODEL.n_reals * sizeof *comp->r);
    comp->time = 0.0;
    comp->mode = INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Component *comp = c;
    update(comp);
    for (size_t i = 0; i < nvr; i++) {
        if (bad_vr(comp, "fmi2GetReal", vr[i]))
            return fmi2Error;
        value[i] = comp->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Component *comp = c;
    int before_run = comp->mode == INSTANTIATED || comp->mode == INITIALIZATION;
    for (size_t i = 0; i < nvr; i++) {
        if (bad_vr(comp, "fmi2SetReal", vr[i]))
            return fmi2Error;
        enum Kind k = MODEL.kind[vr[i]];
        if (k == KIND_STATE || k == KIND_CALCULATED)
            return fail(comp, "fmi2SetReal: value reference %u is calculated by the model, not settable", vr[i]);
        if (k == KIND_PARAMETER && !before_run)
            return fail(comp, "fmi2SetReal: value reference %u is a fixed parameter, settable only "
                        "before fmi2ExitInitializationMode", vr[i]);
        if (k == KIND_PARAMETER && !isfinite(value[i]))
            return fail(comp, "fmi2SetReal: parameter %u set to %g; expected a finite number", vr[i], value[i]);
        comp->r[vr[i]] = value[i];
    }
    return fmi2OK;
}

/* The models have Reals only. */
static fmi2Status no_such(Component *c, const char *function, size_t nvr)
{
    return nvr == 0 ? fmi2OK : fail(c, "%s: this model has no variables of that type", function);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{ (void)vr; (void)value; return no_such(c, "fmi2GetInteger", nvr); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{ (void)vr; (void)value; return no_such(c, "fmi2GetBoolean", nvr); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{ (void)vr; (void)value; return no_such(c, "fmi2GetString", nvr); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{ (void)vr; (void)value; return no_such(c, "fmi2SetInteger", nvr); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{ (void)vr; (void)value; return no_such(c, "fmi2SetBoolean", nvr); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{ (void)vr; (void)value; return no_such(c, "fmi2SetString", nvr); }

/* ------------------------------------------------------------------ FMU state */

static size_t state_size(void) { return sizeof(State) + MODEL.n_reals * sizeof(double); }

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Component *comp = c;
    State *s = *FMUstate ? *FMUstate : malloc(state_size());
    if (!s)
        return fail(comp, "fmi2GetFMUstate: out of memory");
    s->time = comp->time;
    s->mode = comp->mode;
    memcpy(s->r, comp->r, MODEL.n_reals * sizeof(double));
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Component *comp = c;
    const State *s = FMUstate;
    if (!s)
        return fail(comp, "fmi2SetFMUstate: no state given");
    comp->time = s->time;
    comp->mode = s->mode;
    memcpy(comp->r, s->r, MODEL.n_reals * sizeof(double));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)c;
    free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)c; (void)FMUstate;
    *size = state_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte bytes[], size_t size)
{
    if (size != state_size())
        return fail(c, "fmi2SerializeFMUstate: %zu bytes given, %zu needed", size, state_size());
    memcpy(bytes, FMUstate, size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *FMUstate)
{
    if (size != state_size())
        return fail(c, "fmi2DeSerializeFMUstate: %zu bytes given, %zu expected", size, state_size());
    State *s = *FMUstate ? *FMUstate : malloc(size);
    if (!s)
        return fail(c, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(s, bytes, size);
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return fail(c, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=false)");
}

/* ------------------------------------------------------------------ Model Exchange */

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    ((Component *)c)->mode = EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{
    (void)c;
    /* No discrete states, no events: one iteration settles everything. */
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    ((Component *)c)->mode = CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    (void)c; (void)noSetFMUStatePriorToCurrentPoint;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    ((Component *)c)->time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    Component *comp = c;
    if (nx != MODEL.n_states)
        return fail(comp, "fmi2SetContinuousStates: %zu states given, the model has %zu", nx, MODEL.n_states);
    for (size_t i = 0; i < nx; i++)
        comp->r[MODEL.state[i]] = x[i];
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    Component *comp = c;
    if (nx != MODEL.n_states)
        return fail(comp, "fmi2GetContinuousStates: %zu states asked, the model has %zu", nx, MODEL.n_states);
    update(comp);
    for (size_t i = 0; i < nx; i++)
        x[i] = comp->r[MODEL.state[i]];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    Component *comp = c;
    if (nx != MODEL.n_states)
        return fail(comp, "fmi2GetDerivatives: %zu derivatives asked, the model has %zu", nx, MODEL.n_states);
    update(comp);
    for (size_t i = 0; i < nx; i++)
        derivatives[i] = comp->r[MODEL.derivative[i]];
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    (void)eventIndicators;
    return ni == 0 ? fmi2OK : fail(c, "fmi2GetEventIndicators: %zu asked, the model has none", ni);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    (void)c;
    for (size_t i = 0; i < nx; i++)
        x_nominal[i] = 1.0;
    return fmi2OK;
}

/* ------------------------------------------------------------------ Co-Simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)order; (void)value;
    return nvr == 0 ? fmi2OK : fail(c, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)order; (void)value;
    return nvr == 0 ? fmi2OK : fail(c, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder=0)");
}

/* One classic RK4 step of length dt on the states, inputs and parameters held. */
static void rk4(Component *comp, double dt)
{
    const size_t n = MODEL.n_states;
    double *r = comp->r, x0[n], k[n], d[n];  /* d: derivative of the previous stage */
    static const double stage[4] = {0.0, 0.5, 0.5, 1.0}, weight[4] = {1.0, 2.0, 2.0, 1.0};
    for (size_t i = 0; i < n; i++) {
        x0[i] = r[MODEL.state[i]];
        k[i] = 0.0;
    }
    for (int s = 0; s < 4; s++) {
        for (size_t i = 0; i < n; i++)
            r[MODEL.state[i]] = x0[i] + (s ? stage[s] * dt * d[i] : 0.0);
        MODEL.evaluate(r);
        for (size_t i = 0; i < n; i++) {
            d[i] = r[MODEL.derivative[i]];
            k[i] += weight[s] * d[i];
        }
    }
    for (size_t i = 0; i < n; i++)
        r[MODEL.state[i]] = x0[i] + dt / 6.0 * k[i];
    MODEL.evaluate(r);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint)
{
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    Component *comp = c;
    if (comp->mode != STEP)
        return fail(comp, "fmi2DoStep at t = %g s: not in step mode (call fmi2ExitInitializationMode first)",
                    currentCommunicationPoint);
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize))
        return fail(comp, "fmi2DoStep at t = %g s: step %g s; expected a positive finite step",
                    currentCommunicationPoint, communicationStepSize);
    /* The fewest equal internal steps of at most MAX_INTERNAL_STEP (1e-12 absorbs rounding of h). */
    size_t steps = (size_t)ceil(communicationStepSize / MAX_INTERNAL_STEP * (1.0 - 1e-12));
    if (steps == 0)
        steps = 1;
    double dt = communicationStepSize / (double)steps;
    for (size_t j = 0; j < steps; j++)
        rk4(comp, dt);
    comp->time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return fail(c, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{ (void)s; (void)value; return fail(c, "fmi2GetStatus: no asynchronous steps"); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    if (s == fmi2LastSuccessfulTime) {
        *value = ((Component *)c)->time;
        return fmi2OK;
    }
    return fail(c, "fmi2GetRealStatus: only fmi2LastSuccessfulTime");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{ (void)s; (void)value; return fail(c, "fmi2GetIntegerStatus: no integer status"); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{ (void)s; (void)value; return fail(c, "fmi2GetBooleanStatus: no boolean status"); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{ (void)s; (void)value; return fail(c, "fmi2GetStringStatus: no string status"); }
