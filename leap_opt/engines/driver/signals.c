/* The derived signals along a recorded trajectory. */

#include "driver.h"

/* The derived signals (leap_opt.hoppers.leap.dynamics.HopperDynamics.outputs) at n points:
 * rows of x (NE each) in force with the rows index[i] of table (np each); rows of out
 * (n_signals each). */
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
