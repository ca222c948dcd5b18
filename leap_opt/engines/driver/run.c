/* The run loop: leap_run integrates from a hybrid state to a stop time, applies the mode
 * changes it can in C and records points, events and segments. */

#include "driver.h"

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

/* The value rule k records at xe (its output signal, in the mode that ends). */
static double rule_value(Session* s, const double* xe, int k)
{
  double out[LEAP_N_RULES + 1];
  const double* arg[] = {xe, s->p};
  double* res[] = {out};
  return CALL(leap_rule_values, arg, res) ? NAN : out[k];
}

/* xe mapped through the declared reset j: x+ = R(x-, p) (every reset's column computed). */
static int reset_state(Session* s, double* xe, int j)
{
  double out[NE * (LEAP_N_RESETS + 1)];
  const double* arg[] = {xe, s->p};
  double* res[] = {out};
  if (CALL(leap_resets, arg, res)) return -1;
  memcpy(xe, out + (size_t)j * NE, NE * sizeof(double));
  return 0;
}

/* Whether rule k's flag becomes set (always, for a flagless rule). */
static int becomes_set(const Session* s, int k)
{
  int flag = leap_rule_flag[k];
  return flag < 0 || !(s->p[flag] > 0.5);
}

/* Rule k: its flag toggled, its event recorded, its linked flags set, its reset applied. */
static int apply_rule(Session* s, Run* r, double t, double* xe, int k)
{
  double* p = s->p;
  double value = leap_rule_has_value[k] ? rule_value(s, xe, k) : NAN;
  int set = becomes_set(s, k);
  if (leap_rule_flag[k] >= 0) p[leap_rule_flag[k]] = set ? 1.0 : 0.0;
  record_event(r, t, set ? leap_rule_on[k] : leap_rule_off[k], value);
  for (int j = leap_rule_links[k]; j < leap_rule_links[k + 1]; j++)
    p[leap_link_flag[j]] = set ? leap_link_set[j] : leap_link_clear[j];
  return leap_rule_reset[k] >= 0 ? reset_state(s, xe, leap_rule_reset[k]) : 0;
}

/* The law's switch at guard i: the next branch from its table, the input it drives. */
static void switch_branch(Session* s, const Run* r, const double* xe, int i)
{
  double* p = s->p;
  double b = p[LEAP_LAW_BRANCH];
  for (int j = 0; j < LEAP_N_SWITCHES; j++) {
    if (leap_switch_guard[j] != i || !(fabs(b - leap_switch_from[j]) < 0.5)) continue;
    int row = leap_switch_row[j];
    b = row >= 0 && xe[row] < 0 ? leap_switch_if_negative[j] : leap_switch_to[j];
    break;
  }
  p[LEAP_LAW_BRANCH] = b;
  p[LEAP_LAW_DRIVES] = b * r->law_amplitude;
}

/* The transitions of the guards that fired, in guard order, as the Python loop applies them:
 * each guard's rule, or the law's switch; then a change of the law's input is recorded. */
static int apply_transitions(Session* s, Run* r, double t, double* xe, long long fired)
{
  const double before = LEAP_LAW_DRIVES >= 0 ? s->p[LEAP_LAW_DRIVES] : 0.0;
  for (int i = 0; i < s->ng; i++) {
    if (!(fired >> i & 1)) continue;
    int k = leap_guard_rule[i];
    if (k >= 0 && apply_rule(s, r, t, xe, k)) return -1;
    if (k == GUARD_LAW) switch_branch(s, r, xe, i);
  }
  if (LEAP_LAW_DRIVES >= 0 && s->p[LEAP_LAW_DRIVES] != before)
    record_event(r, t, LEAP_LAW_EVENT, s->p[LEAP_LAW_DRIVES]);
  return 0;
}

/* Whether Python must apply the crossing: a guard of its own, or an event it hears. */
static int needs_python(const Session* s, const Run* r, long long fired)
{
  for (int i = 0; i < s->ng; i++) {
    if (!(fired >> i & 1)) continue;
    int k = leap_guard_rule[i];
    if (k == GUARD_PYTHON) return 1;
    if (k >= 0 && (r->hear >> (becomes_set(s, k) ? leap_rule_on[k] : leap_rule_off[k]) & 1))
      return 1;
  }
  return 0;
}

LEAP_API int leap_run(Session* s, Run* r)
{
  double xe[NE];
  double t = r->t0;
  memcpy(xe, r->x, sizeof xe);
  memcpy(s->p, r->p, s->np * sizeof(double));
  r->fired = 0;
  s->message[0] = '\0';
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
    if (apply_transitions(s, r, t, xe, fired)) {
      collect_statistics(s);
      set_message(s, "a reset map failed");
      return STATUS_ERROR;
    }
    record_point(r, t, xe, r->n_seg);
    steps = 0;
    if (r->n_ev > r->max_events || stalled > 1000) { /* chattering between modes */
      status = STATUS_CHATTER;
      break;
    }
    if (r->return_guard >= 0 && (fired >> r->return_guard & 1) && t >= r->return_after) {
      status = STATUS_RETURN;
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
