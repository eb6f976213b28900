// `--shard K/N` and the split of a study's work over N shards (docs/cluster.md,
// "As a job array").
#include <algorithm>
#include <cstddef>
#include <string>
#include <vector>

#include "kdem/cluster.hpp"
#include "kdem/errors.hpp"

namespace kdem {

Shard parse_shard(const std::string& text) {
  const auto slash = text.find('/');
  Shard s;
  std::size_t used_k = 0, used_n = 0;
  bool ok = slash != std::string::npos && slash > 0 && slash + 1 < text.size();
  try {
    if (ok) {
      s.index = std::stoi(text.substr(0, slash), &used_k);
      s.count = std::stoi(text.substr(slash + 1), &used_n);
    }
  } catch (const std::exception&) {
    ok = false;
  }
  ok = ok && used_k == slash && used_n == text.size() - slash - 1 && s.count >= 1 && s.index >= 0 &&
       s.index < s.count;
  if (!ok)
    throw InputError("--shard '" + text +
                     "': expected K/N with N >= 1 and 0 <= K < N (shard K of N, counting from 0, as a Slurm "
                     "array's $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT)");
  return s;
}

std::vector<int> balance_shards(const std::vector<double>& costs, int count) {
  std::vector<std::size_t> order(costs.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return costs[a] > costs[b]; });
  std::vector<double> load(static_cast<std::size_t>(count), 0.0);
  std::vector<int> shard(costs.size(), 0);
  for (const std::size_t g : order) {
    std::size_t best = 0;
    for (std::size_t k = 1; k < load.size(); ++k)
      if (load[k] < load[best]) best = k;
    shard[g] = static_cast<int>(best);
    load[best] += costs[g];
  }
  return shard;
}

}  // namespace kdem
