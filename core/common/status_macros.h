// Early-return helpers for absl::Status / absl::StatusOr.
#ifndef FLATVPR_CORE_COMMON_STATUS_MACROS_H_
#define FLATVPR_CORE_COMMON_STATUS_MACROS_H_

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#define FLATVPR_CONCAT_INNER_(a, b) a##b
#define FLATVPR_CONCAT_(a, b) FLATVPR_CONCAT_INNER_(a, b)

// Returns from the enclosing function if `expr` (an absl::Status) is not OK.
#define FLATVPR_RETURN_IF_ERROR(expr)                \
  do {                                               \
    ::absl::Status flatvpr_status_ = (expr);         \
    if (!flatvpr_status_.ok()) return flatvpr_status_; \
  } while (0)

// `FLATVPR_ASSIGN_OR_RETURN(auto x, MakeX());` assigns the value of a
// StatusOr or returns its error.
#define FLATVPR_ASSIGN_OR_RETURN(lhs, expr) \
  FLATVPR_ASSIGN_OR_RETURN_IMPL_(FLATVPR_CONCAT_(flatvpr_statusor_, __LINE__), lhs, expr)
#define FLATVPR_ASSIGN_OR_RETURN_IMPL_(tmp, lhs, expr) \
  auto tmp = (expr);                                   \
  if (!tmp.ok()) return tmp.status();                  \
  lhs = std::move(tmp).value()

#endif  // FLATVPR_CORE_COMMON_STATUS_MACROS_H_
