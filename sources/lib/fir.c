#include "lib/fir.h"

#include <math.h>
#include <string.h>

double bessel_i0(double x)
{
    /* Power series sum_k ((x/2)^k / k!)^2: converges for all x, to full precision here. */
    double sum = 1.0, term = 1.0, q = 0.25 * x * x;
    for (int k = 1; k < 500; k++) {
        term *= q / ((double)k * (double)k);
        sum += term;
        if (term < 1e-17 * sum) break;
    }
    return sum;
}

static double sinc(double x)
{
    if (x == 0.0) return 1.0;
    double y = M_PI * x;
    return sin(y) / y;
}

bool fir_design(Fir *fir, int order, double cutoff, double sample_period, double kaiser_beta)
{
    memset(fir, 0, sizeof *fir);
    int n = order + 1;
    if (order < 0 || n > FIR_MAX_TAPS || !(sample_period > 0.0) || !(kaiser_beta >= 0.0)) return false;
    double nyquist = 0.5 / sample_period;
    double fc = cutoff / nyquist; /* normalised to the Nyquist frequency, as firwin */
    if (!(fc > 0.0 && fc < 1.0)) return false;
    double alpha = 0.5 * (n - 1);
    double i0_beta = bessel_i0(kaiser_beta);
    double sum = 0.0;
    for (int k = 0; k < n; k++) {
        double m = k - alpha;
        double window = 1.0;
        if (n > 1) {
            double r = m / alpha;
            window = bessel_i0(kaiser_beta * sqrt(fmax(0.0, 1.0 - r * r))) / i0_beta;
        }
        fir->taps[k] = fc * sinc(fc * m) * window;
        sum += fir->taps[k];
    }
    for (int k = 0; k < n; k++) fir->taps[k] /= sum;
    fir->n_taps = n;
    return true;
}

double fir_filter(Fir *fir, double x)
{
    int n = fir->n_taps;
    if (n < 1) return x; /* not designed (cannot happen after initialization): pass through */
    fir->head = (fir->head + n - 1) % n;
    fir->history[fir->head] = x;
    double y = 0.0;
    for (int k = 0; k < n; k++) y += fir->taps[k] * fir->history[(fir->head + k) % n];
    return y;
}
