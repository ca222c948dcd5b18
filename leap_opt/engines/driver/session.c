/* The session: a solver created for one method and tolerances, freed, restarted at a mode
 * change or resumed; its statistics and messages. */

#include "driver.h"

/* A statically linked SUNDIALS from the sundials4py wheel references these hooks of its Python
 * bindings; nothing here creates what they would destroy. Weak, so that a system SUNDIALS that
 * defines or never mentions them is unaffected. */
#define LEAP_NO_OP_HOOK(name) \
  __attribute__((weak)) void name(void* table) { (void)table; }
LEAP_NO_OP_HOOK(SUNContextFunctionTable_Destroy)
LEAP_NO_OP_HOOK(SUNLoggerFunctionTable_Destroy)
LEAP_NO_OP_HOOK(SUNLinearSolverFunctionTable_Destroy)
LEAP_NO_OP_HOOK(SUNNonlinearSolverFunctionTable_Destroy)
LEAP_NO_OP_HOOK(SUNDomEigEstimatorFunctionTable_Destroy)
LEAP_NO_OP_HOOK(SUNStepperFunctionTable_Destroy)
LEAP_NO_OP_HOOK(cvode_user_supplied_fn_table_destroy)
LEAP_NO_OP_HOOK(idas_user_supplied_fn_table_destroy)

/* --- errors ---------------------------------------------------------------------------- */

void set_message(Session* s, const char* text)
{
  snprintf(s->message, sizeof s->message, "%s", text);
}

#if SUNDIALS_VERSION_MAJOR >= 7
void on_error(int line, const char* func, const char* file, const char* msg,
                     SUNErrCode code, void* data, SUNContext ctx)
{
  (void)line; (void)file; (void)code; (void)ctx;
  Session* s = (Session*)data;
  snprintf(s->message, sizeof s->message, "%s: %s", func ? func : "sundials", msg ? msg : "");
}
#else
void on_error(int code, const char* module, const char* func, char* msg, void* data)
{
  (void)module;
  if (code > 0) return; /* a warning */
  Session* s = (Session*)data;
  snprintf(s->message, sizeof s->message, "%s: %s", func ? func : "sundials", msg ? msg : "");
}
#endif

int fail(Session* s, const char* what, int flag)
{
  char text[sizeof s->message];
  char* name = s->method == METHOD_IDAS ? IDAGetReturnFlagName(flag)
                                        : CVodeGetReturnFlagName(flag);
  snprintf(text, sizeof text, "%s returned %s%s%s", what, name ? name : "an error",
           s->message[0] ? ": " : "", s->message);
  free(name); /* SUNDIALS allocates the name */
  set_message(s, text);
  return STATUS_ERROR;
}

/* --- the session ----------------------------------------------------------------------- */

LEAP_API const char* leap_message(Session* s) { return s->message; }

LEAP_API int leap_abi(void) { return LEAP_ABI; }

LEAP_API int leap_sundials_version(void)
{
  return 10000 * SUNDIALS_VERSION_MAJOR + 100 * SUNDIALS_VERSION_MINOR + SUNDIALS_VERSION_PATCH;
}

static size_t work_size(casadi_int* iw_size)
{
  casadi_int arg, res, iw, w, most_w = 0, most_iw = 0;
#define WORK(fn) \
  fn##_work(&arg, &res, &iw, &w); \
  if (w > most_w) most_w = w; \
  if (iw > most_iw) most_iw = iw;
  WORK(leap_rhs) WORK(leap_jac) WORK(leap_guards) WORK(leap_dae) WORK(leap_dae_jac)
  WORK(leap_sensitivity_jac) WORK(leap_signals) WORK(leap_rule_values) WORK(leap_resets)
#undef WORK
  *iw_size = most_iw + 1;
  return (size_t)most_w + 1;
}

static void session_free(Session* s);

/* The error test: the solvers' root-mean-square norm divides by the number of components n,
 * so the energy integrals (whose errors are small against rtol x their size) and IDAS's
 * masked accelerations would loosen the test on the state by sqrt(n / NS). Scaling
 * both tolerances by sqrt(NS / n) makes the state's part of the norm that of an NS-state
 * integrator's, with the integrals' own errors added on top (measured at 2600 N/m, rtol
 * 1e-4: the steady height 1.1 % off unscaled, 0.4 % scaled). */
double tolerance_scale(int n) { return sqrt((double)NS / n); }

/* A solver for one method and tolerances; NULL (with *error set) if SUNDIALS refuses. */
LEAP_API Session* leap_session_new(int method, int np, int ng, double rtol, double atol,
                                   long max_steps, char* error, int error_size)
{
  Session* s = (Session*)calloc(1, sizeof(Session));
  if (!s) { snprintf(error, error_size, "out of memory"); return NULL; }
  s->method = method;
  s->np = np;
  s->ng = ng;
  s->rtol = rtol;
  s->atol = atol;
  s->max_steps = max_steps;
  s->nx = method == METHOD_IDAS ? NY_IDAS : NE;
  casadi_int iw_size;
  size_t w_size = work_size(&iw_size);
  s->w = (double*)calloc(w_size, sizeof(double));
  s->iw = (casadi_int*)calloc(iw_size, sizeof(casadi_int));
  s->p = (double*)calloc(np, sizeof(double));
  s->roots = (int*)calloc(ng, sizeof(int));
  s->sjac = (double*)calloc((size_t)NE * (NE + np), sizeof(double));
  if (!s->w || !s->iw || !s->p || !s->roots || !s->sjac) {
    snprintf(error, error_size, "out of memory");
    session_free(s);
    return NULL;
  }
  if (leap_guards_sparsity_out(0)[0] != ng || leap_rhs_sparsity_in(1)[0] != np) {
    snprintf(error, error_size, "the built model has %lld guards and %lld parameters, "
             "not %d and %d", (long long)leap_guards_sparsity_out(0)[0],
             (long long)leap_rhs_sparsity_in(1)[0], ng, np);
    session_free(s);
    return NULL;
  }
  if (SUNContext_Create(LEAP_COMM, &s->ctx)) {
    snprintf(error, error_size, "SUNContext_Create failed");
    session_free(s);
    return NULL;
  }
#if SUNDIALS_VERSION_MAJOR >= 7
  SUNContext_ClearErrHandlers(s->ctx);
  SUNContext_PushErrHandler(s->ctx, on_error, s);
#endif
#if (SUNDIALS_VERSION_MAJOR >= 7 || (SUNDIALS_VERSION_MAJOR == 6 && SUNDIALS_VERSION_MINOR >= 2)) \
    && SUNDIALS_LOGGING_LEVEL >= 2
  { /* warnings ("t + h = t", ...) go to stdout by default; they are not the user's business
     * (a SUNDIALS built to log less than warnings says so on stderr if given a file) */
    SUNLogger logger;
    if (!SUNContext_GetLogger(s->ctx, &logger)) SUNLogger_SetWarningFilename(logger, "/dev/null");
  }
#endif
  s->y = N_VNew_Serial(s->nx, s->ctx);
  /* the interpolation and the history updates in one pass each: the 10-s trial 10.2 against
   * 10.5 ms (medians of 10 alternating processes; earlier measurements were within noise) */
  if (s->y) N_VEnableFusedOps_Serial(s->y, SUNTRUE);
  s->A = SUNDenseMatrix(s->nx, s->nx, s->ctx);
  if (s->y && s->A)
    s->LS = method == METHOD_CVODES ? block_solver(s->ctx) : SUNLinSol_Dense(s->y, s->A, s->ctx);
  int flag = -1;
  if (s->y && s->LS) {
    N_VConst(0.0, s->y);
    if (method == METHOD_CVODES) {
      s->mem = CVodeCreate(CV_BDF, s->ctx);
      flag = s->mem ? CVodeInit(s->mem, cv_rhs, 0.0, s->y) : -1;
#if SUNDIALS_VERSION_MAJOR < 7
      if (!flag) flag = CVodeSetErrHandlerFn(s->mem, on_error, s);
#endif
      if (!flag) flag = CVodeSetUserData(s->mem, s);
      double f = tolerance_scale(s->nx);
      if (!flag) flag = CVodeSStolerances(s->mem, f * rtol, f * atol);
      if (!flag) flag = CVodeSetLinearSolver(s->mem, s->LS, s->A);
      if (!flag) flag = CVodeSetJacFn(s->mem, cv_jac);
      if (!flag) flag = CVodeSetMaxNumSteps(s->mem, max_steps);
      if (!flag) flag = CVodeRootInit(s->mem, ng, cv_guards);
      if (!flag) flag = CVodeSetNoInactiveRootWarn(s->mem);
    } else {
      s->yp = N_VNew_Serial(s->nx, s->ctx);
      s->id = N_VNew_Serial(s->nx, s->ctx);
      s->mem = s->yp && s->id ? IDACreate(s->ctx) : NULL;
      if (s->mem) {
        N_VConst(0.0, s->yp);
        double* id = N_VGetArrayPointer(s->id);
        for (int i = 0; i < s->nx; i++) id[i] = i < NE ? 1.0 : 0.0;
        flag = IDAInit(s->mem, ida_res, 0.0, s->y, s->yp);
      }
#if SUNDIALS_VERSION_MAJOR < 7
      if (!flag) flag = IDASetErrHandlerFn(s->mem, on_error, s);
#endif
      if (!flag) flag = IDASetUserData(s->mem, s);
      double f = tolerance_scale(s->nx);
      if (!flag) flag = IDASStolerances(s->mem, f * rtol, f * atol);
      if (!flag) flag = IDASetLinearSolver(s->mem, s->LS, s->A);
      if (!flag) flag = IDASetJacFn(s->mem, ida_jac);
      if (!flag) flag = IDASetMaxNumSteps(s->mem, max_steps);
      /* the accelerations jump at impacts: keep them out of the error test */
      if (!flag) flag = IDASetId(s->mem, s->id);
      if (!flag) flag = IDASetSuppressAlg(s->mem, SUNTRUE);
      if (!flag) flag = IDARootInit(s->mem, ng, ida_guards);
      if (!flag) flag = IDASetNoInactiveRootWarn(s->mem);
    }
    if (!flag) {
      int* direction = (int*)malloc(ng * sizeof(int));
      if (!direction) { flag = -1; }
      else {
        for (int i = 0; i < ng; i++) direction[i] = -1;
        flag = method == METHOD_CVODES ? CVodeSetRootDirection(s->mem, direction)
                                       : IDASetRootDirection(s->mem, direction);
        free(direction);
      }
    }
  }
  if (flag) {
    snprintf(error, error_size, "setting up %s failed%s%s",
             method == METHOD_CVODES ? "CVODES" : "IDAS", s->message[0] ? ": " : "",
             s->message);
    session_free(s);
    return NULL;
  }
  return s;
}

static void session_free(Session* s)
{
  if (!s) return;
  free_sensitivities(s);
  if (s->mem) {
    if (s->method == METHOD_CVODES) CVodeFree(&s->mem);
    else IDAFree(&s->mem);
  }
  if (s->LS) SUNLinSolFree(s->LS);
  if (s->A) SUNMatDestroy(s->A);
  if (s->y) N_VDestroy(s->y);
  if (s->yp) N_VDestroy(s->yp);
  if (s->id) N_VDestroy(s->id);
  if (s->ctx) SUNContext_Free(&s->ctx);
  free(s->w); free(s->iw); free(s->p); free(s->roots); free(s->sjac);
  free(s);
}

LEAP_API void leap_session_free(Session* s) { session_free(s); }

/* work counters summed over every integration since the session began */
LEAP_API void leap_statistics(Session* s, long* out)
{
  out[0] = s->steps; out[1] = s->rhs_evals; out[2] = s->jac_evals; out[3] = s->guard_evals;
  out[4] = s->error_test_failures; out[5] = s->convergence_failures; out[6] = s->sens_steps;
}

/* --- restarts and statistics ---------------------------------------------------------- */

void collect_statistics(Session* s)
{
  /* a Get that fails writes nothing: its count then stays as counted */
  long v[6];
  for (int i = 0; i < 6; i++) v[i] = s->counted[i];
  if (s->method == METHOD_CVODES) {
    CVodeGetNumSteps(s->mem, &v[0]);
    CVodeGetNumRhsEvals(s->mem, &v[1]);
    CVodeGetNumJacEvals(s->mem, &v[2]);
    CVodeGetNumGEvals(s->mem, &v[3]);
    CVodeGetNumErrTestFails(s->mem, &v[4]);
    CVodeGetNumNonlinSolvConvFails(s->mem, &v[5]);
  } else {
    IDAGetNumSteps(s->mem, &v[0]);
    IDAGetNumResEvals(s->mem, &v[1]);
    IDAGetNumJacEvals(s->mem, &v[2]);
    IDAGetNumGEvals(s->mem, &v[3]);
    IDAGetNumErrTestFails(s->mem, &v[4]);
    IDAGetNumNonlinSolvConvFails(s->mem, &v[5]);
  }
  long* total[6] = {&s->steps, &s->rhs_evals, &s->jac_evals, &s->guard_evals,
                    &s->error_test_failures, &s->convergence_failures};
  for (int i = 0; i < 6; i++) {
    if (v[i] >= s->counted[i]) *total[i] += v[i] - s->counted[i];
    s->counted[i] = v[i];
  }
}


/* (Re)start the integrator at (t, xe) in the mode s->p, to stop at t_stop.
 *
 * The energy integrals restart from zero in every mode, their values so far kept aside: the
 * relative tolerance then weighs their errors against what the mode adds, not against the
 * whole run's total, which would leave them all but uncontrolled late in a run (measured: a
 * 1-kHz servo loop, restarted every sample, closed its books to 2.9e-3 of the input instead
 * of 1e-4). */
int restart(Session* s, double t, const double* xe, double t_stop)
{
  memset(s->counted, 0, sizeof s->counted); /* the solver's counters start again */
  double* y = N_VGetArrayPointer(s->y);
  memcpy(y, xe, NS * sizeof(double));
  for (int i = NS; i < NE; i++) {
    s->energy0[i - NS] = xe[i];
    y[i] = 0.0;
  }
  int flag;
  if (s->method == METHOD_CVODES) {
    flag = CVodeReInit(s->mem, t, s->y);
    if (!flag) flag = CVodeSetStopTime(s->mem, t_stop);
  } else { /* consistent rates and accelerations from the explicit form */
    double* yp = N_VGetArrayPointer(s->yp);
    const double* arg[] = {y, s->p};
    double* res[] = {yp};
    if (CALL(leap_rhs, arg, res)) { set_message(s, "the right-hand side failed"); return -1; }
    for (int i = 0; i < LEAP_NZ; i++) {
      y[NE + i] = yp[leap_z_seed[i]];
      yp[NE + i] = 0.0;
    }
    flag = IDAReInit(s->mem, t, s->y, s->yp);
    if (!flag) flag = IDASetStopTime(s->mem, t_stop);
  }
  return flag;
}

/* Go on from where the integrator stopped, in the same mode, to a new stop time: at a clock
 * event that changed nothing (a sampled loop holding its voltage). A restart there would cost
 * a first-order start every sample; at 1 kHz those starts biased the sampled bang-bang law's
 * steady height by -1.8 % at rtol 1e-4, atol 1e-5 (benchmarks/bench_accuracy.py). */
int resume(Session* s, double t_stop)
{
  return s->method == METHOD_CVODES ? CVodeSetStopTime(s->mem, t_stop)
                                    : IDASetStopTime(s->mem, t_stop);
}
