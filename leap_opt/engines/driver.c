/* The compiled engine's driver: the LEAP hopper's hybrid dynamics integrated by SUNDIALS
 * CVODES (ODE form) or IDAS (DAE form) with their own root finding.
 *
 * The model functions come from leap_model.c, which CasADi generates for one model shape (Kf
 * profile size, friction or none) and one set of controller guards
 * (leap_opt/engines/compiled.py). Every model value is a parameter, so one build serves every
 * model of that shape.
 *
 * State: xe = [q1, q2, q1', q2', I, the six energy integrals of the audit] (CVODES), or
 * [xe, q1'', q2''] (IDAS, the accelerations algebraic). The energy integrals are states, not
 * quadratures: measured, that took fewer steps and less time (one vector instead of two), and
 * the audit's books close on error-controlled values. The parameter vector p ends with the
 * mode: the three contact flags, the voltage, the apex flag, then the controller's
 * parameters.
 *
 * leap_run integrates from a hybrid state until a stop time and applies, in C, every mode
 * change it can: contacts (eq (5) on the ground and both stroke stops), the apex, and the
 * bang-bang law of eq (6) when the controller is that law. It returns to Python only at what
 * Python must decide: a guard of a controller written in Python, a hopper event such a
 * controller hears, an apex Python asked for (a drop, the end of one hop), or full buffers.
 * leap_propagate integrates one mode with forward sensitivities (CVODES) for the orbit
 * solver's return-map Jacobian: of the state with its energy integrals, or of the state alone
 * when no energy's derivatives are asked for.
 *
 * Guards are >= 0 while their mode holds and cross to < 0 when it must change: the root
 * direction is -1 for all of them. The generated guards are shifted by leap-opt's FIRE_TOL
 * (1e-12), so that one resting at exactly zero (the stroke on its extended stop in free fall)
 * is active rather than deactivated by the solver, and fires exactly where the Python loops
 * fire.
 */

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cvodes/cvodes.h>
#include <idas/idas.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_config.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include "leap_model.h"

#define LEAP_ABI 3
/* what Python calls; everything else stays inside the library */
#define LEAP_API __attribute__((visibility("default")))

#if SUNDIALS_VERSION_MAJOR >= 7
#define LEAP_COMM SUN_COMM_NULL
#else
#define LEAP_COMM NULL
#endif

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

enum { NS = 5, NE = 11, NY_IDAS = NE + 2 }; /* the hopper's state; with its energies */
enum { Q1, Q2, V1, V2, CURRENT };
enum { METHOD_CVODES = 0, METHOD_IDAS = 1 };
enum { LAW_PYTHON = 0, LAW_BANG_BANG = 1 };
enum { HEAR_GROUND = 1, HEAR_APEX = 2 };

/* what leap_run returns */
enum {
  STATUS_END = 0,    /* reached the stop time */
  STATUS_PYTHON = 1, /* a crossing for Python to apply (run->fired); nothing applied */
  STATUS_APEX = 2,   /* an apex at or after apex_return_after, transitions applied */
  STATUS_FULL = 3,   /* buffers nearly full at a mode change (applied): call again */
  STATUS_ERROR = -1, /* see leap_message */
  STATUS_CHATTER = -2 /* more events than max_events (at run->t) */
};

/* event kinds, in the order of leap_opt.engines.compiled.EVENT_KINDS */
enum {
  EV_TOUCHDOWN, EV_LIFT_OFF, EV_MAX_STOP_CONTACT, EV_MAX_STOP_RELEASE,
  EV_MIN_STOP_CONTACT, EV_MIN_STOP_RELEASE, EV_VOLTAGE_SWITCH, EV_APEX
};

typedef struct {
  int method, np, ng, mode0, nx;
  double rtol, atol;
  long max_steps;
  SUNContext ctx;
  void* mem;
  N_Vector y, yp, id;
  SUNMatrix A;
  SUNLinearSolver LS;
  double* p; /* the mode in force; callbacks read it */
  double energy0[NE - NS]; /* the energy integrals where the mode began (see restart) */
  double* w; /* CasADi work space, large enough for every function */
  casadi_int* iw;
  int* roots;
  char message[600];
  long steps, rhs_evals, jac_evals, guard_evals, error_test_failures, convergence_failures;
  long counted[6]; /* the solver's own counters already summed since its last restart */
  /* the sensitivity solver (CVODES on the state, NS, or on it with its energy integrals, NE) */
  void* smem;
  N_Vector sy;
  N_Vector* syS;
  int sNs, sNx;
  SUNMatrix sA;
  SUNLinearSolver sLS;
  const double* sdp;
  double* sjac; /* [d rhs / d xe | d rhs / d p], column-major */
  long sens_steps;
} Session;

typedef struct {
  /* in */
  double t0, t_stop, out_dt, apex_return_after, law_voltage;
  int law, hear, out_cap, ev_cap, seg_cap;
  int resume; /* go on where the last run stopped (x and p unchanged): no restart */
  long max_events;
  double* x; /* NE: the state at t0 on entry, at run->t on return */
  double* p; /* np: the mode at t0 on entry, the one in force at run->t on return */
  double* out_t;
  double* out_x; /* out_cap x NE */
  int* out_seg;
  double* ev_t;
  double* ev_value;
  int* ev_kind;
  double* seg_t0;
  double* seg_t1;
  double* seg_x0; /* seg_cap x NE */
  double* seg_x1;
  double* seg_p; /* seg_cap x np */
  long long* seg_fired;
  /* in and out: what the buffers hold (the driver appends; segments are numbered in them) */
  int n_out, n_ev, n_seg;
  /* out */
  double t;
  long long fired;
} Run;

/* --- errors ---------------------------------------------------------------------------- */

static void set_message(Session* s, const char* text)
{
  snprintf(s->message, sizeof s->message, "%s", text);
}

#if SUNDIALS_VERSION_MAJOR >= 7
static void on_error(int line, const char* func, const char* file, const char* msg,
                     SUNErrCode code, void* data, SUNContext ctx)
{
  (void)line; (void)file; (void)code; (void)ctx;
  Session* s = (Session*)data;
  snprintf(s->message, sizeof s->message, "%s: %s", func ? func : "sundials", msg ? msg : "");
}
#else
static void on_error(int code, const char* module, const char* func, char* msg, void* data)
{
  (void)module;
  if (code > 0) return; /* a warning */
  Session* s = (Session*)data;
  snprintf(s->message, sizeof s->message, "%s: %s", func ? func : "sundials", msg ? msg : "");
}
#endif

static int fail(Session* s, const char* what, int flag)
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

/* --- CasADi functions ------------------------------------------------------------------ */

#define CALL(fn, args, results) \
  (fn((const casadi_real**)(args), (casadi_real**)(results), s->iw, s->w, 0) ? -1 : 0)

static int cv_rhs(sunrealtype t, N_Vector y, N_Vector ydot, void* data)
{
  (void)t;
  Session* s = (Session*)data;
  const double* arg[] = {N_VGetArrayPointer(y), s->p};
  double* res[] = {N_VGetArrayPointer(ydot)};
  return CALL(leap_rhs, arg, res);
}

static int cv_jac(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void* data, N_Vector t1,
                  N_Vector t2, N_Vector t3)
{
  (void)t; (void)fy; (void)t1; (void)t2; (void)t3;
  Session* s = (Session*)data;
  const double* arg[] = {N_VGetArrayPointer(y), s->p};
  double* res[] = {SM_DATA_D(J)}; /* dense, column-major, like CasADi's output */
  return CALL(leap_jac, arg, res);
}

/* y's first n components as the state with its energy integrals, xe (NE), the rest zero:
 * nothing in the hopper's state's right-hand side depends on the energy integrals. */
static void with_energies(N_Vector y, int n, double* xe)
{
  memcpy(xe, N_VGetArrayPointer(y), n * sizeof(double));
  for (int i = n; i < NE; i++) xe[i] = 0.0;
}

/* The hopper's state alone (NS), for the sensitivities without the energy integrals. */
static int cv_rhs_state(sunrealtype t, N_Vector y, N_Vector ydot, void* data)
{
  (void)t;
  Session* s = (Session*)data;
  double xe[NE], out[NE];
  with_energies(y, NS, xe);
  const double* arg[] = {xe, s->p};
  double* res[] = {out};
  if (CALL(leap_rhs, arg, res)) return -1;
  memcpy(N_VGetArrayPointer(ydot), out, NS * sizeof(double));
  return 0;
}

static int cv_jac_state(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void* data,
                        N_Vector t1, N_Vector t2, N_Vector t3)
{
  (void)t; (void)fy; (void)t1; (void)t2; (void)t3;
  Session* s = (Session*)data;
  double xe[NE];
  with_energies(y, NS, xe);
  const double* arg[] = {xe, s->p};
  double* res[] = {s->sjac};
  if (CALL(leap_jac, arg, res)) return -1;
  double* m = SM_DATA_D(J);
  for (int c = 0; c < NS; c++)
    for (int r = 0; r < NS; r++) m[c * NS + r] = s->sjac[c * NE + r];
  return 0;
}

static int cv_guards(sunrealtype t, N_Vector y, double* g, void* data)
{
  (void)t;
  Session* s = (Session*)data;
  const double* arg[] = {N_VGetArrayPointer(y), s->p};
  double* res[] = {g};
  return CALL(leap_guards, arg, res);
}

/* IDAS: F(y, y') = [y'(0:NE) - f(xe, z); Newton's laws (3), (4) in z], y = [xe, z] */
static int ida_res(sunrealtype t, N_Vector y, N_Vector yp, N_Vector r, void* data)
{
  (void)t;
  Session* s = (Session*)data;
  double out[NY_IDAS];
  const double* arg[] = {N_VGetArrayPointer(y), s->p};
  double* res[] = {out};
  if (CALL(leap_dae, arg, res)) return -1;
  const double* d = N_VGetArrayPointer(yp);
  double* f = N_VGetArrayPointer(r);
  for (int i = 0; i < NE; i++) f[i] = d[i] - out[i];
  for (int i = NE; i < NY_IDAS; i++) f[i] = out[i];
  return 0;
}

static int ida_jac(sunrealtype t, sunrealtype cj, N_Vector y, N_Vector yp, N_Vector r,
                   SUNMatrix J, void* data, N_Vector t1, N_Vector t2, N_Vector t3)
{
  (void)t; (void)yp; (void)r; (void)t1; (void)t2; (void)t3;
  Session* s = (Session*)data;
  double* m = SM_DATA_D(J);
  const double* arg[] = {N_VGetArrayPointer(y), s->p};
  double* res[] = {m};
  if (CALL(leap_dae_jac, arg, res)) return -1;
  for (int col = 0; col < NY_IDAS; col++)
    for (int row = 0; row < NE; row++) m[col * NY_IDAS + row] = -m[col * NY_IDAS + row];
  for (int i = 0; i < NE; i++) m[i * NY_IDAS + i] += cj;
  return 0;
}

static int ida_guards(sunrealtype t, N_Vector y, N_Vector yp, double* g, void* data)
{
  (void)yp;
  return cv_guards(t, y, g, data);
}

/* --- the Newton systems' linear solver ------------------------------------------------ */

/* The energy integrals do not feed back into the hopper's state, so CVODES's Newton matrix
 * M = I - gamma J has the block form [[M11, 0], [M21, I]], M11 the 5 x 5 block of the state:
 * solved as such it cost about a quarter of a dense LU solve of the whole (measured when
 * there were ten components: the dense solve was a sixth of a whole run).
 * leap_opt.engines.compiled checks that the generated Jacobian has that structure. The matrix
 * is n x n, n = NE, or NS for the state alone (no M21). */

typedef struct {
  double lu[NS * NS]; /* column-major LU factors of M11, row-pivoted */
  double inverse_diagonal[NS]; /* of U: the solves multiply (a division costs ~15 cycles) */
  int pivot[NS];
} BlockLU;

static SUNLinearSolver_Type block_type(SUNLinearSolver S)
{
  (void)S;
  return SUNLINEARSOLVER_DIRECT;
}

static int block_setup(SUNLinearSolver S, SUNMatrix A)
{
  BlockLU* f = (BlockLU*)S->content;
  const double* m = SM_DATA_D(A);
  const sunindextype n = SM_ROWS_D(A);
  double* a = f->lu;
  for (int c = 0; c < NS; c++)
    for (int r = 0; r < NS; r++) a[c * NS + r] = m[c * n + r];
  for (int k = 0; k < NS; k++) { /* Gaussian elimination with partial pivoting */
    int p = k;
    for (int r = k + 1; r < NS; r++)
      if (fabs(a[k * NS + r]) > fabs(a[k * NS + p])) p = r;
    f->pivot[k] = p;
    if (a[k * NS + p] == 0.0) return k + 1; /* singular: CVODES retries with a new matrix */
    if (p != k)
      for (int c = 0; c < NS; c++) {
        double t = a[c * NS + k];
        a[c * NS + k] = a[c * NS + p];
        a[c * NS + p] = t;
      }
    double inv = f->inverse_diagonal[k] = 1.0 / a[k * NS + k];
    for (int r = k + 1; r < NS; r++) a[k * NS + r] *= inv;
    for (int c = k + 1; c < NS; c++) {
      double u = a[c * NS + k];
      if (u != 0.0)
        for (int r = k + 1; r < NS; r++) a[c * NS + r] -= a[k * NS + r] * u;
    }
  }
  return 0;
}

static int block_solve(SUNLinearSolver S, SUNMatrix A, N_Vector x, N_Vector b, sunrealtype tol)
{
  (void)tol;
  const BlockLU* f = (const BlockLU*)S->content;
  const double* m = SM_DATA_D(A);
  const sunindextype n = SM_ROWS_D(A);
  const double* a = f->lu;
  double* v = N_VGetArrayPointer(x);
  const double* rhs = N_VGetArrayPointer(b);
  double y[NS];
  for (int i = 0; i < NS; i++) y[i] = rhs[i];
  for (int k = 0; k < NS; k++) { /* every row swap first (L is stored in the final order) */
    int p = f->pivot[k];
    if (p != k) { double t = y[k]; y[k] = y[p]; y[p] = t; }
  }
  for (int k = 0; k < NS; k++) /* L */
    for (int r = k + 1; r < NS; r++) y[r] -= a[k * NS + r] * y[k];
  for (int k = NS - 1; k >= 0; k--) { /* U */
    y[k] *= f->inverse_diagonal[k];
    for (int r = 0; r < k; r++) y[r] -= a[k * NS + r] * y[k];
  }
  for (int r = NS; r < n; r++) { /* the energy rows: M21 x1 + x2 = b2 */
    double sum = rhs[r];
    for (int c = 0; c < NS; c++) sum -= m[c * n + r] * y[c];
    v[r] = sum;
  }
  for (int i = 0; i < NS; i++) v[i] = y[i];
  return 0;
}

static int block_free(SUNLinearSolver S)
{
  if (!S) return 0;
  free(S->content);
  S->content = NULL;
  SUNLinSolFreeEmpty(S);
  return 0;
}

static SUNLinearSolver block_solver(SUNContext ctx)
{
  SUNLinearSolver S = SUNLinSolNewEmpty(ctx);
  if (!S) return NULL;
  S->content = calloc(1, sizeof(BlockLU));
  if (!S->content) { SUNLinSolFreeEmpty(S); return NULL; }
  S->ops->gettype = block_type;
  S->ops->setup = block_setup;
  S->ops->solve = block_solve;
  S->ops->free = block_free;
  return S;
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
  WORK(leap_sensitivity_jac) WORK(leap_signals)
#undef WORK
  *iw_size = most_iw + 1;
  return (size_t)most_w + 1;
}

static void session_free(Session* s);

/* The error test: the solvers' root-mean-square norm divides by the number of components n,
 * so the energy integrals (whose errors are small against rtol x their size) and IDAS's
 * masked accelerations would loosen the test on the hopper's state by sqrt(n / NS). Scaling
 * both tolerances by sqrt(NS / n) makes the state's part of the norm that of a five-state
 * integrator's, with the integrals' own errors added on top (measured at 2600 N/m, rtol
 * 1e-4: the steady height 1.1 % off unscaled, 0.4 % scaled). */
static double tolerance_scale(int n) { return sqrt((double)NS / n); }

/* A solver for one method and tolerances; NULL (with *error set) if SUNDIALS refuses. */
LEAP_API Session* leap_session_new(int method, int np, int ng, int mode0, double rtol,
                                   double atol, long max_steps, char* error, int error_size)
{
  Session* s = (Session*)calloc(1, sizeof(Session));
  if (!s) { snprintf(error, error_size, "out of memory"); return NULL; }
  s->method = method;
  s->np = np;
  s->ng = ng;
  s->mode0 = mode0;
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

static void free_sensitivities(Session* s)
{
  if (s->smem) CVodeFree(&s->smem);
  if (s->syS) N_VDestroyVectorArray(s->syS, s->sNs);
  if (s->sy) N_VDestroy(s->sy);
  if (s->sLS) SUNLinSolFree(s->sLS);
  if (s->sA) SUNMatDestroy(s->sA);
  s->smem = NULL; s->syS = NULL; s->sy = NULL; s->sLS = NULL; s->sA = NULL; s->sNs = 0;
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

/* --- one run --------------------------------------------------------------------------- */

static void collect_statistics(Session* s)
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
static int restart(Session* s, double t, const double* xe, double t_stop)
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
    y[NE] = yp[V1];
    y[NE + 1] = yp[V2];
    yp[NE] = yp[NE + 1] = 0.0;
    flag = IDAReInit(s->mem, t, s->y, s->yp);
    if (!flag) flag = IDASetStopTime(s->mem, t_stop);
  }
  return flag;
}

/* Go on from where the integrator stopped, in the same mode, to a new stop time: at a clock
 * event that changed nothing (a sampled loop holding its voltage). A restart there would cost
 * a first-order start every sample; at 1 kHz those starts biased the sampled bang-bang law's
 * steady height by -1.8 % at rtol 1e-4, atol 1e-5 (benchmarks/bench_accuracy.py). */
static int resume(Session* s, double t_stop)
{
  return s->method == METHOD_CVODES ? CVodeSetStopTime(s->mem, t_stop)
                                    : IDASetStopTime(s->mem, t_stop);
}

/* The state with its energy integrals from the run since the mode began. */
static void solution(const Session* s, double* xe)
{
  const double* y = N_VGetArrayPointer(s->y);
  memcpy(xe, y, NS * sizeof(double));
  for (int i = NS; i < NE; i++) xe[i] = y[i] + s->energy0[i - NS];
}

/* One internal step towards the stop time (or to a root, or to the stop time itself); the
 * state with its energy integrals at *t goes to xe. */
static int step(Session* s, double t_stop, double* t, double* xe)
{
  int flag = s->method == METHOD_CVODES ? CVode(s->mem, t_stop, s->y, t, CV_ONE_STEP)
                                        : IDASolve(s->mem, t_stop, t, s->y, s->yp, IDA_ONE_STEP);
  if (flag >= 0) solution(s, xe);
  return flag;
}

/* The state at a time inside the last step, from the integrator's interpolant. */
static int interpolate(Session* s, double t, double* xe)
{
  int flag = s->method == METHOD_CVODES ? CVodeGetDky(s->mem, t, 0, s->y)
                                        : IDAGetDky(s->mem, t, 0, s->y);
  if (!flag) solution(s, xe);
  return flag;
}

static int is_root(const Session* s, int flag)
{
  return s->method == METHOD_CVODES ? flag == CV_ROOT_RETURN : flag == IDA_ROOT_RETURN;
}

static long long fired_guards(Session* s)
{
  int flag = s->method == METHOD_CVODES ? CVodeGetRootInfo(s->mem, s->roots)
                                        : IDAGetRootInfo(s->mem, s->roots);
  long long fired = 0;
  if (flag) return 0;
  for (int i = 0; i < s->ng; i++)
    if (s->roots[i]) fired |= 1LL << i;
  return fired;
}

static void record_point(Run* r, double t, const double* xe, int segment)
{
  if (r->n_out >= r->out_cap) return; /* sized by the caller never to happen */
  r->out_t[r->n_out] = t;
  memcpy(r->out_x + (size_t)r->n_out * NE, xe, NE * sizeof(double));
  r->out_seg[r->n_out] = segment;
  r->n_out++;
}

static void record_event(Run* r, double t, int kind, double value)
{
  if (r->n_ev >= r->ev_cap) return; /* the caller's margin makes this unreachable */
  r->ev_t[r->n_ev] = t;
  r->ev_kind[r->n_ev] = kind;
  r->ev_value[r->n_ev] = value;
  r->n_ev++;
}

static void open_segment(Session* s, Run* r, double t, const double* xe)
{
  int k = r->n_seg;
  r->seg_t0[k] = t;
  memcpy(r->seg_x0 + (size_t)k * NE, xe, NE * sizeof(double));
  memcpy(r->seg_p + (size_t)k * s->np, s->p, s->np * sizeof(double));
}

static void close_segment(Run* r, double t, const double* xe, long long fired)
{
  int k = r->n_seg;
  r->seg_t1[k] = t;
  memcpy(r->seg_x1 + (size_t)k * NE, xe, NE * sizeof(double));
  r->seg_fired[k] = fired;
  r->n_seg++;
}

/* The mode changes of the guards that fired, in guard order, as the Python loop applies
 * them: contacts toggle (the ground also arms or disarms the apex), an apex is recorded, the
 * bang-bang law switches its branch (voltage = branch x law_voltage). */
static void apply_transitions(Session* s, Run* r, double t, const double* xe, long long fired)
{
  double* p = s->p;
  int ground = s->mode0, armed = s->mode0 + 4, volts = s->mode0 + 3, branch = s->mode0 + 6;
  double before = p[volts];
  for (int i = 0; i < s->ng; i++) {
    if (!(fired >> i & 1)) continue;
    if (i < 3) {
      p[ground + i] = p[ground + i] > 0.5 ? 0.0 : 1.0;
      int active = p[ground + i] > 0.5;
      record_event(r, t, 2 * i + (active ? 0 : 1), NAN);
      if (i == 0) p[armed] = active ? 0.0 : 1.0;
    } else if (i == s->ng - 1) {
      p[armed] = 0.0;
      record_event(r, t, EV_APEX, xe[Q1] - xe[Q2]);
    } else if (r->law == LAW_BANG_BANG) { /* guard 3: flight threshold, 4: stroke reversal */
      double b = p[branch];
      if (i == 3) b = fabs(b) < 0.5 ? (xe[V2] < 0 ? -1.0 : 1.0) : 0.0;
      else b = -b;
      p[branch] = b;
      p[volts] = b * r->law_voltage;
    }
  }
  if (p[volts] != before) record_event(r, t, EV_VOLTAGE_SWITCH, p[volts]);
}

static int needs_python(const Session* s, const Run* r, long long fired)
{
  if (r->law != LAW_PYTHON) return 0;
  long long apex = 1LL << (s->ng - 1);
  long long controller = ((1LL << (s->ng - 1)) - 1) & ~7LL;
  return (fired & controller) || ((fired & 1) && (r->hear & HEAR_GROUND)) ||
         ((fired & apex) && (r->hear & HEAR_APEX));
}

LEAP_API int leap_run(Session* s, Run* r)
{
  double xe[NE];
  double t = r->t0;
  memcpy(xe, r->x, sizeof xe);
  memcpy(s->p, r->p, s->np * sizeof(double));
  r->fired = 0;
  s->message[0] = '\0';
  const long long apex_bit = 1LL << (s->ng - 1);
  const int margin = s->ng + 2; /* events one instant can add */
  int status = STATUS_END, stalled = 0;
  double last_event = -INFINITY;

  int flag = r->resume ? resume(s, r->t_stop) : restart(s, t, xe, r->t_stop);
  if (flag) { collect_statistics(s); return fail(s, "re-initialisation", flag); }
  open_segment(s, r, t, xe);
  /* the output grid: multiples of out_dt after t0, interpolated inside the steps */
  long long next_k = (long long)floor(t / r->out_dt + 1e-9) + 1;
  long steps = 0; /* since the last recorded point, against max_steps */
  for (;;) {
    flag = step(s, r->t_stop, &t, xe);
    if (flag >= 0 && ++steps > s->max_steps) {
      collect_statistics(s);
      char text[160];
      snprintf(text, sizeof text, "%s_TOO_MUCH_WORK: more than %ld internal steps between "
               "recorded points, at t = %.9g s", s->method == METHOD_CVODES ? "CV" : "IDA",
               s->max_steps, t);
      set_message(s, text);
      return STATUS_ERROR;
    }
    if (flag < 0) {
      collect_statistics(s);
      char what[96];
      snprintf(what, sizeof what, "%s at t = %.9g s", s->method == METHOD_CVODES ? "CVode"
               : "IDASolve", t);
      return fail(s, what, flag);
    }
    for (double grid = r->out_dt * next_k; grid < t && grid < r->t_stop;
         grid = r->out_dt * ++next_k) {
      double at[NE];
      if (interpolate(s, grid, at)) break; /* outside the last step: cannot happen */
      record_point(r, grid, at, r->n_seg);
      steps = 0;
    }
    if (!is_root(s, flag)) {
      if (t < r->t_stop) continue;
      close_segment(r, t, xe, 0); /* the end */
      record_point(r, t, xe, r->n_seg - 1);
      status = STATUS_END;
      break;
    }
    long long fired = fired_guards(s);
    if (!fired) continue; /* nothing crossed downwards */
    stalled = t <= last_event ? stalled + 1 : 0;
    last_event = t;
    close_segment(r, t, xe, fired);
    if (needs_python(s, r, fired)) {
      r->fired = fired;
      status = STATUS_PYTHON;
      break;
    }
    apply_transitions(s, r, t, xe, fired);
    record_point(r, t, xe, r->n_seg);
    steps = 0;
    if (r->n_ev > r->max_events || stalled > 1000) { /* chattering between modes */
      status = STATUS_CHATTER;
      break;
    }
    if ((fired & apex_bit) && t >= r->apex_return_after) {
      status = STATUS_APEX;
      break;
    }
    if (t >= r->t_stop) { /* a crossing exactly at the end */
      status = STATUS_END;
      break;
    }
    if (r->n_seg + 1 >= r->seg_cap || r->n_ev + margin >= r->ev_cap ||
        r->n_out + 2 >= r->out_cap) {
      status = STATUS_FULL;
      break;
    }
    collect_statistics(s);
    flag = restart(s, t, xe, r->t_stop);
    if (flag) return fail(s, "re-initialisation", flag);
    open_segment(s, r, t, xe);
  }
  collect_statistics(s);
  r->t = t;
  memcpy(r->x, xe, sizeof xe);
  memcpy(r->p, s->p, s->np * sizeof(double));
  return status;
}

/* --- forward sensitivities over one mode ----------------------------------------------- */

/* s_j' = (df/dxe) s_j + (df/dp) dp_j, in the sNx rows integrated. The energy integrals do
 * not feed back (the columns of df/dxe past NS are zero), and df/dp is evaluated only when a
 * direction moves the parameters (an orbit's return map alone needs none: measured with the
 * state's columns only, a hop's sensitivities took 8.5 ms against 9.8 ms; fused vector
 * operations took off 5 % more). */
static int sens_directions(int ns, sunrealtype t, N_Vector y, N_Vector ydot, N_Vector* yS,
                           N_Vector* ySdot, void* data, N_Vector t1, N_Vector t2)
{
  (void)t; (void)ydot; (void)t1; (void)t2;
  Session* s = (Session*)data;
  const int n = s->sNx;
  double xe[NE];
  with_energies(y, n, xe);
  const double* arg[] = {xe, s->p};
  double* res[] = {s->sjac, s->sjac + NE * NE};
  if (s->sdp ? CALL(leap_sensitivity_jac, arg, res) : CALL(leap_jac, arg, res)) return -1;
  const double* jx = s->sjac;
  const double* jp = s->sjac + NE * NE;
  for (int j = 0; j < ns; j++) {
    const double* v = N_VGetArrayPointer(yS[j]);
    double* out = N_VGetArrayPointer(ySdot[j]);
    for (int row = 0; row < n; row++) out[row] = 0.0;
    for (int col = 0; col < NS; col++) {
      double a = v[col];
      for (int row = 0; row < n; row++) out[row] += jx[col * NE + row] * a;
    }
    if (!s->sdp) continue;
    const double* dp = s->sdp + (size_t)j * s->np;
    for (int col = 0; col < s->np; col++) {
      double a = dp[col];
      if (a != 0.0)
        for (int row = 0; row < n; row++) out[row] += jp[col * NE + row] * a;
    }
  }
  return 0;
}

/* The sensitivity solver for ns directions in n rows (NS or NE). */
static int sensitivity_solver(Session* s, int ns, int n)
{
  if (s->smem && s->sNs == ns && s->sNx == n) return 0;
  free_sensitivities(s);
  s->sy = N_VNew_Serial(n, s->ctx);
  if (s->sy) N_VEnableFusedOps_Serial(s->sy, SUNTRUE);
  s->syS = s->sy ? N_VCloneVectorArray(ns, s->sy) : NULL;
  s->sA = SUNDenseMatrix(n, n, s->ctx);
  s->sLS = s->sy && s->sA ? block_solver(s->ctx) : NULL;
  if (!s->syS || !s->sLS) { set_message(s, "out of memory"); return -1; }
  s->sNs = ns;
  s->sNx = n;
  N_VConst(0.0, s->sy);
  for (int j = 0; j < ns; j++) N_VConst(0.0, s->syS[j]);
  s->smem = CVodeCreate(CV_BDF, s->ctx);
  int flag = s->smem ? CVodeInit(s->smem, n == NE ? cv_rhs : cv_rhs_state, 0.0, s->sy) : -1;
#if SUNDIALS_VERSION_MAJOR < 7
  if (!flag) flag = CVodeSetErrHandlerFn(s->smem, on_error, s);
#endif
  if (!flag) flag = CVodeSetUserData(s->smem, s);
  double f = tolerance_scale(n);
  if (!flag) flag = CVodeSStolerances(s->smem, f * s->rtol, f * s->atol);
  if (!flag) flag = CVodeSetLinearSolver(s->smem, s->sLS, s->sA);
  if (!flag) flag = CVodeSetJacFn(s->smem, n == NE ? cv_jac : cv_jac_state);
  if (!flag) flag = CVodeSetMaxNumSteps(s->smem, s->max_steps);
  if (!flag) flag = CVodeSensInit(s->smem, ns, CV_SIMULTANEOUS, sens_directions, s->syS);
  /* The sensitivities are in the error test: in the stroke's stiff stop contacts they have
   * transients the state does not (measured without: return-map derivatives off by up to 60 %
   * over such a mode while the state agreed). Their tolerances are ten times the state's:
   * measured, the height gradients stayed within 2e-4 of the reference at rtol 1e-6 (the
   * state's own error) with a quarter fewer steps. The simultaneous corrector cost 20-60 %
   * less than the staggered one. */
  if (!flag) {
    double* tolerance = (double*)malloc(ns * sizeof(double));
    if (!tolerance) { set_message(s, "out of memory"); return -1; }
    for (int j = 0; j < ns; j++) tolerance[j] = 10.0 * f * s->atol;
    flag = CVodeSensSStolerances(s->smem, 10.0 * f * s->rtol, tolerance);
    free(tolerance);
  }
  if (!flag) flag = CVodeSetSensErrCon(s->smem, SUNTRUE);
  return flag;
}

/* x(span) from xe0 in the mode p, and dxf = dx(span)/d(directions): the ns columns of dx (n
 * rows each: NE, or NS for the state alone) perturb the start, the columns of dp (np each)
 * the parameters. With n = NS the energy integrals are not integrated: xf's are NaN. */
LEAP_API int leap_propagate(Session* s, const double* xe0, const double* p, double span, int ns,
                            int n, const double* dx, const double* dp, double* xf, double* dxf)
{
  s->message[0] = '\0';
  if (n != NS && n != NE) { set_message(s, "leap_propagate: n must be NS or NE"); return -1; }
  memcpy(s->p, p, s->np * sizeof(double));
  if (span <= 0.0) {
    memcpy(xf, xe0, NE * sizeof(double));
    memcpy(dxf, dx, (size_t)ns * n * sizeof(double));
    return 0;
  }
  int flag = sensitivity_solver(s, ns, n);
  if (flag) return fail(s, "setting up the sensitivities", flag);
  s->sdp = NULL; /* (see sens_directions) */
  for (size_t i = 0; i < (size_t)ns * s->np; i++)
    if (dp[i] != 0.0) { s->sdp = dp; break; }
  /* the energy integrals from zero, as in restart: the start's values and their derivatives
   * are added back at the end */
  double* y0 = N_VGetArrayPointer(s->sy);
  memcpy(y0, xe0, NS * sizeof(double));
  for (int i = NS; i < n; i++) y0[i] = 0.0;
  for (int j = 0; j < ns; j++) {
    double* v = N_VGetArrayPointer(s->syS[j]);
    memcpy(v, dx + (size_t)j * n, NS * sizeof(double));
    for (int i = NS; i < n; i++) v[i] = 0.0;
  }
  flag = CVodeReInit(s->smem, 0.0, s->sy);
  if (!flag) flag = CVodeSensReInit(s->smem, CV_SIMULTANEOUS, s->syS);
  if (!flag) flag = CVodeSetStopTime(s->smem, span);
  if (flag) return fail(s, "re-initialising the sensitivities", flag);
  double t = 0.0;
  flag = CVode(s->smem, span, s->sy, &t, CV_NORMAL);
  long steps = 0;
  if (!CVodeGetNumSteps(s->smem, &steps)) s->sens_steps += steps;
  if (flag < 0) return fail(s, "CVode (sensitivities)", flag);
  flag = CVodeGetSens(s->smem, &t, s->syS);
  if (flag) return fail(s, "CVodeGetSens", flag);
  const double* y = N_VGetArrayPointer(s->sy);
  for (int i = 0; i < NE; i++) xf[i] = i < NS ? y[i] : i < n ? y[i] + xe0[i] : NAN;
  for (int j = 0; j < ns; j++) {
    double* out = dxf + (size_t)j * n;
    memcpy(out, N_VGetArrayPointer(s->syS[j]), n * sizeof(double));
    for (int i = NS; i < n; i++) out[i] += dx[(size_t)j * n + i];
  }
  return 0;
}

/* --- signals --------------------------------------------------------------------------- */

/* The derived signals (leap_opt.dynamics.HopperDynamics.outputs) at n points: rows of x (NE
 * each) in force with the rows index[i] of table (np each); rows of out (n_signals each). */
LEAP_API int leap_signals_at(Session* s, int n, const double* x, const int* index,
                             const double* table, double* out)
{
  casadi_int n_signals = leap_signals_sparsity_out(0)[0];
  for (int i = 0; i < n; i++) {
    const double* arg[] = {x + (size_t)i * NE, table + (size_t)index[i] * s->np};
    double* res[] = {out + (size_t)i * n_signals};
    if (CALL(leap_signals, arg, res)) return -1;
  }
  return 0;
}
