/* The exported linear + neural twin beside a logged axis: reads "u y" pairs at the model step
 * (one pair a line), starts from the first MODEL_LEAD of them, then prints y_hat for each later
 * input; the last line on stderr is the twin's RMS error against the measured y. */
#include <math.h>
#include <stdio.h>
#include "model.h"

int main(int argc, char** argv) {
  FILE* in = argc == 2 ? fopen(argv[1], "r") : NULL;
  model_real u0[MODEL_LEAD], y0[MODEL_LEAD];
  model_state s;
  double u, y, se = 0.0;
  long k = 0;
  for (; in && fscanf(in, "%lf %lf", &u, &y) == 2; ++k) {
    if (k < MODEL_LEAD) { /* measured history: the twin's start */
      u0[k] = (model_real)u, y0[k] = (model_real)y;
      if (k == MODEL_LEAD - 1) model_init(u0, y0, &s);
      continue;
    }
    const double y_hat = (double)model_step(&s, (model_real)u); /* y(k) from u(k) alone */
    printf("%.17g\n", y_hat);
    se += (y - y_hat) * (y - y_hat);
  }
  if (k <= MODEL_LEAD) return 2;
  fprintf(stderr, "twin: %ld samples, RMS error %.6g\n", k - MODEL_LEAD,
          sqrt(se / (k - MODEL_LEAD)));
  return 0;
}
