/* The integrators' callbacks: CVODES's right-hand sides and Jacobians (of the state with its
 * energy integrals, and of the state alone for the sensitivities), IDAS's residual and its
 * Jacobian, and the guards of both. */

#include "driver.h"

int cv_rhs(sunrealtype t, N_Vector y, N_Vector ydot, void* data)
{
  (void)t;
  Session* s = (Session*)data;
  const double* arg[] = {N_VGetArrayPointer(y), s->p};
  double* res[] = {N_VGetArrayPointer(ydot)};
  return CALL(leap_rhs, arg, res);
}

int cv_jac(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void* data, N_Vector t1,
                  N_Vector t2, N_Vector t3)
{
  (void)t; (void)fy; (void)t1; (void)t2; (void)t3;
  Session* s = (Session*)data;
  const double* arg[] = {N_VGetArrayPointer(y), s->p};
  double* res[] = {SM_DATA_D(J)}; /* dense, column-major, like CasADi's output */
  return CALL(leap_jac, arg, res);
}

/* y's first n components as the state with its energy integrals, xe (NE), the rest zero:
 * nothing in the state's right-hand side depends on the energy integrals. */
void with_energies(N_Vector y, int n, double* xe)
{
  memcpy(xe, N_VGetArrayPointer(y), n * sizeof(double));
  for (int i = n; i < NE; i++) xe[i] = 0.0;
}

/* The state alone (NS), for the sensitivities without the energy integrals. */
int cv_rhs_state(sunrealtype t, N_Vector y, N_Vector ydot, void* data)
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

int cv_jac_state(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void* data,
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

int cv_guards(sunrealtype t, N_Vector y, double* g, void* data)
{
  (void)t;
  Session* s = (Session*)data;
  const double* arg[] = {N_VGetArrayPointer(y), s->p};
  double* res[] = {g};
  return CALL(leap_guards, arg, res);
}

/* IDAS: F(y, y') = [y'(0:NE) - f(xe, z); Newton's laws (3), (4) in z], y = [xe, z] */
int ida_res(sunrealtype t, N_Vector y, N_Vector yp, N_Vector r, void* data)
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

int ida_jac(sunrealtype t, sunrealtype cj, N_Vector y, N_Vector yp, N_Vector r,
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

int ida_guards(sunrealtype t, N_Vector y, N_Vector yp, double* g, void* data)
{
  (void)yp;
  return cv_guards(t, y, g, data);
}
