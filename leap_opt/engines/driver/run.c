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
