/* Forward sensitivities over one mode (leap_propagate), for the orbit solver's Jacobians. */

#include "driver.h"

void free_sensitivities(Session* s)
{
  if (s->smem) CVodeFree(&s->smem);
  if (s->syS) N_VDestroyVectorArray(s->syS, s->sNs);
  if (s->sy) N_VDestroy(s->sy);
  if (s->sLS) SUNLinSolFree(s->sLS);
  if (s->sA) SUNMatDestroy(s->sA);
  s->smem = NULL; s->syS = NULL; s->sy = NULL; s->sLS = NULL; s->sA = NULL; s->sNs = 0;
}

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
