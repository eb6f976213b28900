// Throughput of the scalar operations that bound the contact law
// (docs/performance.md, "This machine's limit"): nanoseconds per division and per
// square root in double and float, over 8 independent chains (so the divider's
// throughput, not its latency, is measured), and per double -> float conversion.
//   g++ -O2 -march=native -std=c++17 -o build/fp_rates bench/fp_rates.cpp && build/fp_rates
#include <chrono>
#include <cmath>
#include <cstdio>

template <class T, class Op>
double ns_per_op(Op op, const char* name) {
  const long n = 20000000;
  T a[8];
  for (int k = 0; k < 8; ++k) a[k] = T(1.0 + 0.1 * k);
  const auto t0 = std::chrono::steady_clock::now();
  for (long i = 0; i < n; ++i)
    for (int k = 0; k < 8; ++k) a[k] = op(a[k]);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  double sum = 0;
  for (int k = 0; k < 8; ++k) sum += double(a[k]);
  const double ns = s / (8.0 * n) * 1e9;
  std::printf("%-28s %6.2f ns per operation (checksum %g)\n", name, ns, sum);
  return ns;
}

int main() {
  for (int rep = 0; rep < 2; ++rep) {
    ns_per_op<double>([](double x) { return 1.0000001 / x; }, "double division");
    ns_per_op<double>([](double x) { return std::sqrt(x) + 0.5; }, "double sqrt (+ add)");
    ns_per_op<float>([](float x) { return 1.0000001f / x; }, "float division");
    ns_per_op<float>([](float x) { return std::sqrt(x) + 0.5f; }, "float sqrt (+ add)");
    ns_per_op<double>([](double x) { return x * 1.0000001 + 0.5; }, "double multiply + add");
    ns_per_op<double>([](double x) { return double(float(x)) * 0.999 + 0.001; },
                      "double->float->double (+ mul, add)");
  }
}
