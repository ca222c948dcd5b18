/* The Newton systems' linear solver: a block LU that uses the energy integrals' structure. */

#include <math.h>

#include "driver.h"

/* The energy integrals do not feed back into the state x, so CVODES's Newton matrix
 * M = I - gamma J has the block form [[M11, 0], [M21, I]], M11 the NS x NS block of the state:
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

SUNLinearSolver block_solver(SUNContext ctx)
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
