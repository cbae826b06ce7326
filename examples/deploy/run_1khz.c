/* The exported controller at its control period on a recorded reference (one value a line). */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <time.h>
#include "controller.h"

static controller_real r[1000000];

int main(int argc, char** argv) {
  FILE* in = argc == 2 ? fopen(argv[1], "r") : NULL;
  long n = 0, k;
  double v;
  struct timespec t;
  while (in && n < 1000000 && fscanf(in, "%lf", &v) == 1) r[n++] = (controller_real)v;
  if (!in || n == 0) return 2;
  fclose(in);
  clock_gettime(CLOCK_MONOTONIC, &t);
  for (k = 0; k < n; ++k) {
    controller_real w[CONTROLLER_WINDOW];
    controller_window(r, n, k, w);                  /* r_k, r_k+s, ..., r_k+N4*s */
    printf("%.17g\n", (double)controller_step(w)); /* u_k: send it to the drive here */
    t.tv_nsec += (long)(CONTROLLER_PERIOD_S * 1e9); /* then wait for the next period */
    if (t.tv_nsec >= 1000000000L) t.tv_nsec -= 1000000000L, t.tv_sec += 1;
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, NULL);
  }
  return 0;
}
