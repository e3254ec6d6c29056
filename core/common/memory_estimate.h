// What a computation's parameters make it allocate, estimated before it
// runs, term by term, so that a request whose parameters would exhaust the
// process's memory is refused naming the parameter (instead of the process
// dying of std::bad_alloc half-way). Each module estimates its own work
// (learn::EstimateTrainingMemory, em::EstimateEmMemory, ...); the
// estimates are upper-ish bounds of what the code allocates at its peak,
// not measurements.
//
// Thread-safety: a value type.
#ifndef FLATVPR_CORE_COMMON_MEMORY_ESTIMATE_H_
#define FLATVPR_CORE_COMMON_MEMORY_ESTIMATE_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/string_view.h"

namespace flatvpr {

struct MemoryEstimate {
  struct Term {
    std::string what;  // the parameter(s) that drive it, e.g. "hidden_dim 512"
    int64_t bytes = 0;
  };
  std::vector<Term> terms;

  // Adds `bytes` (clamped to ≥ 0) described by `what`.
  void Add(std::string what, double bytes) {
    const double clamped = bytes < 0 ? 0.0 : bytes;
    terms.push_back({std::move(what), clamped > 9.0e18 ? INT64_MAX : static_cast<int64_t>(clamped)});
  }
  void Append(const MemoryEstimate& other) {
    terms.insert(terms.end(), other.terms.begin(), other.terms.end());
  }

  int64_t total_bytes() const {
    int64_t total = 0;
    for (const Term& term : terms) {
      total = term.bytes > INT64_MAX - total ? INT64_MAX : total + term.bytes;
    }
    return total;
  }

  // OK when total_bytes() ≤ budget_bytes; else ResourceExhausted saying
  // "<computation> would need about <total> (<largest term's what>: <its
  // bytes>), more than <limit_name> = <budget>".
  absl::Status CheckWithin(int64_t budget_bytes, absl::string_view computation,
                           absl::string_view limit_name) const {
    const int64_t total = total_bytes();
    if (total <= budget_bytes) return absl::OkStatus();
    const Term* largest = nullptr;
    for (const Term& term : terms) {
      if (largest == nullptr || term.bytes > largest->bytes) largest = &term;
    }
    return absl::ResourceExhaustedError(absl::StrCat(
        computation, " would need about ", HumanBytes(total), " of memory (",
        largest != nullptr ? largest->what : "", ": ",
        largest != nullptr ? HumanBytes(largest->bytes) : "", "), more than ", limit_name, " = ",
        HumanBytes(budget_bytes), "; lower that parameter"));
  }

  // "1.5 GiB", "12.0 MiB", "800 B".
  static std::string HumanBytes(int64_t bytes) {
    const double b = static_cast<double>(bytes);
    if (b >= 1024.0 * 1024 * 1024) return absl::StrFormat("%.1f GiB", b / (1024.0 * 1024 * 1024));
    if (b >= 1024.0 * 1024) return absl::StrFormat("%.1f MiB", b / (1024.0 * 1024));
    if (b >= 1024.0) return absl::StrFormat("%.1f KiB", b / 1024.0);
    return absl::StrCat(bytes, " B");
  }
};

}  // namespace flatvpr

#endif  // FLATVPR_CORE_COMMON_MEMORY_ESTIMATE_H_
