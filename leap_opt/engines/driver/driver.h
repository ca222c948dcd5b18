/* The compiled engine's driver, shared by its parts: the types, the constants and the functions
 * one part calls in another (internal: the library exports the LEAP_API functions alone).
 *
 * The driver integrates a hybrid system with SUNDIALS CVODES (ODE form) or IDAS (DAE form) and
 * their own root finding. It knows no hopper: the generated leap_model.h gives the dimensions
 * (LEAP_NS, LEAP_NE, LEAP_NZ) and the transition tables (leap_opt/core/transitions.py, emitted by
 * leap_opt/engines/compiled.py), leap_model.c the model's functions (CasADi's code for one
 * model shape and one controller class; every model value is a parameter, so one build serves
 * every model of that shape). Its parts: callbacks.c (the integrators' right-hand sides,
 * Jacobians and guards), block_solver.c (the Newton systems' linear solver), session.c (a
 * solver created, freed, restarted, resumed; statistics, messages), run.c (the run loop with
 * the transitions and the records), sensitivities.c (leap_propagate) and signals.c (the
 * derived signals along a run).
 *
 * State: xe = [x (NS), the energy integrals of the audit] (NE, CVODES), or [xe, z] (IDAS, the
 * NZ algebraic variables z seeded at a restart from the right-hand side's rows leap_z_seed).
 * The energy integrals are states, not quadratures: measured, that took fewer steps and less
 * time (one vector instead of two), and the audit's books close on error-controlled values.
 * The parameter vector p holds the mode: its flags (toggled by the rules), the input, the
 * controller's parameters.
 *
 * leap_run integrates from a hybrid state until a stop time and applies, in C, every
 * transition its tables hold: a guard's rule (toggle a flag, record an event with its value,
 * set linked flags, apply a reset) and the controller's switching law when it declares one.
 * It returns to Python only at what Python must decide: a guard without a rule or law (a
 * controller written in Python), an event such a controller hears (a bit mask over the event
 * codes), the guard Python asked to return at (the apex: a drop, the end of one hop), or full
 * buffers. leap_propagate integrates one mode with forward sensitivities (CVODES) for the
 * orbit solver's return-map Jacobian: of the state with its energy integrals, or of the state
 * alone when no energy's derivatives are asked for.
 *
 * Guards are >= 0 while their mode holds and cross to < 0 when it must change: the root
 * direction is -1 for all of them. The generated guards are shifted by leap-opt's FIRE_TOL
 * (1e-12), so that one resting at exactly zero (the stroke on its extended stop in free fall)
 * is active rather than deactivated by the solver, and fires exactly where the Python loops
 * fire.
 */

#ifndef LEAP_DRIVER_H
#define LEAP_DRIVER_H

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

#include "leap_model.h" /* generated: the model's functions, dimensions and tables */

#define LEAP_ABI 4
/* what Python calls; everything else stays inside the library */
#define LEAP_API __attribute__((visibility("default")))

#if SUNDIALS_VERSION_MAJOR >= 7
#define LEAP_COMM SUN_COMM_NULL
#else
#define LEAP_COMM NULL
#endif

/* the state; with its energy integrals; with the algebraic variables (IDAS) */
enum { NS = LEAP_NS, NE = LEAP_NE, NY_IDAS = LEAP_NE + LEAP_NZ };
enum { METHOD_CVODES = 0, METHOD_IDAS = 1 };
/* leap_guard_rule's entries for a guard without a rule: Python's, or the law's */
enum { GUARD_PYTHON = -1, GUARD_LAW = -2 };

/* what leap_run returns */
enum {
  STATUS_END = 0,    /* reached the stop time */
  STATUS_PYTHON = 1, /* a crossing for Python to apply (run->fired); nothing applied */
  STATUS_RETURN = 2, /* return_guard fired at or after return_after, transitions applied */
  STATUS_FULL = 3,   /* buffers nearly full at a mode change (applied): call again */
  STATUS_ERROR = -1, /* see leap_message */
  STATUS_CHATTER = -2 /* more events than max_events (at run->t) */
};

typedef struct {
  int method, np, ng, nx;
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
  double t0, t_stop, out_dt;
  double return_after; /* return once return_guard fires at or after this time */
  double law_amplitude; /* the law's input is its branch times this */
  int return_guard, out_cap, ev_cap, seg_cap;
  int resume; /* go on where the last run stopped (x and p unchanged): no restart */
  long long hear; /* bit mask over the event codes: what a Python controller hears */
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

#define CALL(fn, args, results) \
  (fn((const casadi_real**)(args), (casadi_real**)(results), s->iw, s->w, 0) ? -1 : 0)

/* session.c */
void set_message(Session* s, const char* text);
int fail(Session* s, const char* what, int flag);
double tolerance_scale(int n);
#if SUNDIALS_VERSION_MAJOR >= 7
void on_error(int line, const char* func, const char* file, const char* msg, SUNErrCode code,
              void* data, SUNContext ctx);
#else
void on_error(int code, const char* module, const char* func, char* msg, void* data);
#endif
void collect_statistics(Session* s);
int restart(Session* s, double t, const double* xe, double t_stop);
int resume(Session* s, double t_stop);

/* callbacks.c */
int cv_rhs(sunrealtype t, N_Vector y, N_Vector ydot, void* data);
int cv_jac(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void* data, N_Vector t1,
           N_Vector t2, N_Vector t3);
void with_energies(N_Vector y, int n, double* xe);
int cv_rhs_state(sunrealtype t, N_Vector y, N_Vector ydot, void* data);
int cv_jac_state(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void* data, N_Vector t1,
                 N_Vector t2, N_Vector t3);
int cv_guards(sunrealtype t, N_Vector y, double* g, void* data);
int ida_res(sunrealtype t, N_Vector y, N_Vector yp, N_Vector r, void* data);
int ida_jac(sunrealtype t, sunrealtype cj, N_Vector y, N_Vector yp, N_Vector r, SUNMatrix J,
            void* data, N_Vector t1, N_Vector t2, N_Vector t3);
int ida_guards(sunrealtype t, N_Vector y, N_Vector yp, double* g, void* data);

/* block_solver.c */
SUNLinearSolver block_solver(SUNContext ctx);

/* sensitivities.c */
void free_sensitivities(Session* s);

#endif
