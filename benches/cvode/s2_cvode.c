/* S2 (docs/model.md, "The standard scenarios") with SUNDIALS CVODE (BDF, dense analytic Jacobian): the comparison point
 * for `pneuhyd bench`. Same model, same law, same event (root of y - (y_op - tol)), the
 * law's kinks as stop times with a re-initialisation after each, output at 1 kHz.
 *
 * usage: s2_cvode RTOL REPEAT OUT.csv   -> prints median_us steps rhs jac t_op
 */
#include <cvode/cvode.h>
#include <math.h>
#include <nvector/nvector_serial.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>
#include <time.h>

/* Reference rig (docs/model.md, "Rig parameters"). */
static const double M = 5.0, CETA = 300.0, FR = 0.0, C = 0.5, SP = 4.908738521e-4, SH = 8.765043503e-4,
                    VP0 = 2.0e-5, VH0 = 4.0e-5, E = 7.0e8, RHO = 870.0, PA = 7.0e5, P0 = 1.013e5, TA = 293.15,
                    RG = 287.05, CHI = 1.4, SNP = 1.0e-5, SNH = 3.93e-6, PHC = 5.0e5, DPL = 1.0e3, ZL = 0.999;
/* S2 law. */
static const double UP = 0.75, TAR = 0.1, TR = 1.0, UF = 0.1, TF = 1.2, YOP = 0.13, TOL = 5e-5, TC = 0.03;

static double cvalve, cthr, rt, bcrit, e1, e2, ipsib, nlam, slam;
static double t_op = -1.0; /* stop instant, < 0 until it fires */

static double law_u(double t, double *slope) {
  double u, s = 0.0;
  if (t < TAR) { u = UP * t / TAR; s = UP / TAR; }
  else if (t < TR) u = UP;
  else if (t < TF) { u = UP + (UF - UP) * (t - TR) / (TF - TR); s = (UF - UP) / (TF - TR); }
  else u = UF;
  if (t_op >= 0.0) {
    double u0; /* opening at t_op from the base law */
    double tt = t_op;
    if (tt < TAR) u0 = UP * tt / TAR; else if (tt < TR) u0 = UP; else if (tt < TF) u0 = UP + (UF - UP) * (tt - TR) / (TF - TR); else u0 = UF;
    if (t < t_op + TC) { u = u0 * (1.0 - (t - t_op) / TC); s = -u0 / TC; } else { u = 0.0; s = 0.0; }
  }
  if (slope) *slope = s;
  return u;
}

static void nflow(double z, double *n, double *dn) {
  if (z > ZL) { *n = slam * (1.0 - z); *dn = -slam; }
  else if (z > bcrit) {
    double a = pow(z, e1), c = pow(z, e2), psi = a - c; if (psi < 0) psi = 0;
    *n = sqrt(psi * ipsib);
    *dn = *n > 0 ? 0.5 * ((e1 * a - e2 * c) / z) * ipsib / *n : 0.0;
  } else { *n = 1.0; *dn = 0.0; }
}

/* mass flow a -> b and partials */
static void vflow(double a, double b, double *f, double *da, double *db) {
  double n, dn, z;
  if (a >= b) { z = b / a; nflow(z, &n, &dn); *f = cvalve * a * n; *da = cvalve * (n - z * dn); *db = cvalve * dn; }
  else { z = a / b; nflow(z, &n, &dn); *f = -cvalve * b * n; *da = -cvalve * dn; *db = -cvalve * (n - z * dn); }
}

static void thr(double u, double dp, double *q, double *dq) {
  double s = dp * dp + DPL * DPL, s14 = 1.0 / sqrt(sqrt(s));
  *q = cthr * u * dp * s14;
  *dq = cthr * u * s14 / s * (0.5 * dp * dp + DPL * DPL);
}

static int rhs(double t, N_Vector X, N_Vector Xd, void *ud) {
  (void)ud;
  double *x = N_VGetArrayPointer(X), *d = N_VGetArrayPointer(Xd);
  double y = x[0], v = x[1];
  double vh1 = VH0 + (C - y) * SH, vh2 = VH0 + y * SH, vp1 = VP0 + y * SP, vp2 = VP0 + (C - y) * SP;
  double q, dq, m1, m2, t1, t2;
  thr(law_u(t, NULL), x[2] - x[3], &q, &dq);
  vflow(PA, x[4], &m1, &t1, &t2);
  vflow(x[5], P0, &m2, &t1, &t2);
  d[0] = v;
  d[1] = ((x[4] - x[5]) * SP - (x[2] - x[3]) * SH - CETA * v - FR) / M;
  d[2] = E / vh1 * (SH * v - q);
  d[3] = E / vh2 * (q - SH * v);
  d[4] = CHI / vp1 * (m1 * rt - x[4] * SP * v);
  d[5] = CHI / vp2 * (x[5] * SP * v - m2 * rt);
  return 0;
}

static int jac(double t, N_Vector X, N_Vector fX, SUNMatrix J, void *ud, N_Vector t1, N_Vector t2, N_Vector t3) {
  (void)ud; (void)t1; (void)t2; (void)t3;
  double *x = N_VGetArrayPointer(X), *f = N_VGetArrayPointer(fX);
  double y = x[0], v = x[1];
  double vh1 = VH0 + (C - y) * SH, vh2 = VH0 + y * SH, vp1 = VP0 + y * SP, vp2 = VP0 + (C - y) * SP;
  double q, dq, m1, m2, a, dm1, dm2, b;
  thr(law_u(t, NULL), x[2] - x[3], &q, &dq);
  vflow(PA, x[4], &m1, &a, &dm1);
  vflow(x[5], P0, &m2, &dm2, &b);
  SUNMatZero(J);
#define S(i, j, val) SM_ELEMENT_D(J, i, j) = (val)
  S(0, 1, 1.0);
  S(1, 1, -CETA / M); S(1, 2, -SH / M); S(1, 3, SH / M); S(1, 4, SP / M); S(1, 5, -SP / M);
  S(2, 0, f[2] * SH / vh1); S(2, 1, E * SH / vh1); S(2, 2, -E / vh1 * dq); S(2, 3, E / vh1 * dq);
  S(3, 0, -f[3] * SH / vh2); S(3, 1, -E * SH / vh2); S(3, 2, E / vh2 * dq); S(3, 3, -E / vh2 * dq);
  S(4, 0, -f[4] * SP / vp1); S(4, 1, -CHI / vp1 * x[4] * SP); S(4, 4, CHI / vp1 * (rt * dm1 - SP * v));
  S(5, 0, f[5] * SP / vp2); S(5, 1, CHI / vp2 * x[5] * SP); S(5, 5, CHI / vp2 * (SP * v - rt * dm2));
  return 0;
}

static int groot(double t, N_Vector X, double *g, void *ud) {
  (void)t; (void)ud;
  g[0] = N_VGetArrayPointer(X)[0] - (YOP - TOL);
  return 0;
}

static double now_us(void) {
  struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1e6 + ts.tv_nsec * 1e-3;
}

/* CVodeReInit zeroes the counters: add them to the totals first. */
static void reinit(void *mem, double t, N_Vector X, long *st, long *nf, long *nj) {
  long s, f, j;
  CVodeGetNumSteps(mem, &s); CVodeGetNumRhsEvals(mem, &f); CVodeGetNumJacEvals(mem, &j);
  *st += s; *nf += f; *nj += j;
  CVodeReInit(mem, t, X);
}

static double T_END = 3.0; static int NS = 3000;

static int cmp(const void *a, const void *b) { double x = *(double *)a, y = *(double *)b; return (x > y) - (x < y); }

/* One run to T_END; fills out[(NS+1)*6] when non-null; returns steps etc. */
static void run(double rtol, double *out, long *steps, long *nrhs, long *njac) {
  SUNContext ctx; SUNContext_Create(NULL, &ctx);
  N_Vector X = N_VNew_Serial(6, ctx), AT = N_VNew_Serial(6, ctx);
  double *x = N_VGetArrayPointer(X), *at = N_VGetArrayPointer(AT);
  double y0 = 0.02, vh1 = VH0 + (C - y0) * SH, vh2 = VH0 + y0 * SH, d = ((PA - P0) * SP - FR) / SH;
  x[0] = y0; x[1] = 0; x[2] = PHC + d * vh2 / (vh1 + vh2); x[3] = PHC - d * vh1 / (vh1 + vh2); x[4] = PA; x[5] = P0;
  at[0] = C * rtol; at[1] = 0.1 * rtol; for (int i = 2; i < 6; i++) at[i] = PA * rtol;
  t_op = -1.0;
  void *mem = CVodeCreate(CV_BDF, ctx);
  CVodeInit(mem, rhs, 0.0, X);
  CVodeSVtolerances(mem, rtol, AT);
  SUNMatrix A = SUNDenseMatrix(6, 6, ctx);
  SUNLinearSolver LS = SUNLinSol_Dense(X, A, ctx);
  CVodeSetLinearSolver(mem, LS, A);
  CVodeSetJacFn(mem, jac);
  CVodeSetMaxNumSteps(mem, 1000000);
  CVodeRootInit(mem, 1, groot);
  CVodeSetStabLimDet(mem, SUNTRUE);
  double kinks[8] = {TAR, TR, TF, T_END}; int nk = 4, ki = 0;
  double t = 0.0; int k = 1;
  if (out) memcpy(out, x, 6 * sizeof(double));
  long st_total = 0, rhs_total = 0, jac_total = 0;
  while (k <= NS) {
    double tout = k * 1e-3;
    double tstop = kinks[ki];
    CVodeSetStopTime(mem, tstop);
    double tgt = tout < tstop ? tout : tstop;
    int flag = CVode(mem, tgt, X, &t, CV_NORMAL);
    if (flag < 0) { fprintf(stderr, "CVODE failed %d at t=%g\n", flag, t); exit(1); }
    if (flag == CV_ROOT_RETURN && t_op < 0) {
      t_op = t;
      CVodeRootInit(mem, 0, NULL);
      /* new kinks: t_op + TC */
      nk = 0; kinks[nk++] = t_op + TC; kinks[nk++] = T_END; ki = 0;
      reinit(mem, t, X, &st_total, &rhs_total, &jac_total);
      continue;
    }
    if (flag == CV_TSTOP_RETURN || (t >= tstop)) {
      if (tstop < T_END) { ki++; reinit(mem, t, X, &st_total, &rhs_total, &jac_total); }
    }
    if (t >= tout - 1e-15) { if (out) memcpy(out + 6 * k, x, 6 * sizeof(double)); k++; }
  }
  long s, nf, nj;
  CVodeGetNumSteps(mem, &s); CVodeGetNumRhsEvals(mem, &nf); CVodeGetNumJacEvals(mem, &nj);
  st_total += s; rhs_total += nf; jac_total += nj;
  *steps = st_total; *nrhs = rhs_total; *njac = jac_total;
  N_VDestroy(X); N_VDestroy(AT); SUNMatDestroy(A); SUNLinSolFree(LS); CVodeFree(&mem); SUNContext_Free(&ctx);
}

int main(int argc, char **argv) {
  if (argc < 4) { fprintf(stderr, "usage: %s RTOL REPEAT OUT.csv [T_END]\n", argv[0]); return 2; }
  double rtol = atof(argv[1]); int rep = atoi(argv[2]);
  if (argc > 4) { T_END = atof(argv[4]); NS = (int)(T_END * 1000.0 + 0.5); }
  double chi = CHI;
  double K = sqrt(chi / RG * pow(2.0 / (chi + 1.0), (chi + 1.0) / (chi - 1.0)));
  cvalve = K * SNP / sqrt(TA); cthr = SNH * sqrt(2.0 / RHO); rt = RG * TA;
  bcrit = pow(2.0 / (chi + 1.0), chi / (chi - 1.0)); e1 = 2.0 / chi; e2 = (chi + 1.0) / chi;
  ipsib = 1.0 / (pow(bcrit, e1) - pow(bcrit, e2));
  nlam = sqrt((pow(ZL, e1) - pow(ZL, e2)) * ipsib); slam = nlam / (1.0 - ZL);
  double *out = malloc(sizeof(double) * 6 * (NS + 1));
  long steps, nrhs, njac;
  run(rtol, out, &steps, &nrhs, &njac);
  double first_top = t_op;
  double *us = malloc(sizeof(double) * rep);
  for (int r = 0; r < rep; r++) { double t0 = now_us(); long a, b, c; run(rtol, NULL, &a, &b, &c); us[r] = now_us() - t0; }
  qsort(us, rep, sizeof(double), cmp);
  FILE *f = fopen(argv[3], "w");
  fprintf(f, "time_s,position_m,velocity_m_s,p_h1_pa,p_h2_pa,p_p1_pa,p_p2_pa\n");
  for (int k = 0; k <= NS; k++) {
    fprintf(f, "%.3f", k * 1e-3);
    for (int i = 0; i < 6; i++) fprintf(f, ",%.17g", out[6 * k + i]);
    fprintf(f, "\n");
  }
  fclose(f);
  printf("{\"rtol\": %g, \"median_us\": %.1f, \"steps\": %ld, \"rhs\": %ld, \"jac\": %ld, \"t_op\": %.12f}\n", rtol, us[rep / 2], steps,
         nrhs, njac, first_top);
  return 0;
}
