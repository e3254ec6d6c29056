#include "server/byte_budget.h"

#include "absl/strings/str_cat.h"

namespace flatvpr::server {

ByteBudget::Reservation& ByteBudget::Reservation::operator=(Reservation&& other) noexcept {
  if (this != &other) {
    Release();
    budget_ = std::exchange(other.budget_, nullptr);
    bytes_ = std::exchange(other.bytes_, 0);
  }
  return *this;
}

absl::Status ByteBudget::Reservation::Grow(int64_t bytes) {
  if (bytes <= 0 || budget_ == nullptr) return absl::OkStatus();
  std::lock_guard<std::mutex> lock(budget_->mu_);
  if (bytes > budget_->capacity_ - budget_->held_) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "uploads and imports in progress hold ", budget_->held_, " bytes; ", bytes,
        " more would exceed ", budget_->limit_name_, " ", budget_->capacity_,
        "; nothing stored, retry later"));
  }
  budget_->held_ += bytes;
  bytes_ += bytes;
  return absl::OkStatus();
}

void ByteBudget::Reservation::Release() {
  if (budget_ == nullptr || bytes_ == 0) return;
  std::lock_guard<std::mutex> lock(budget_->mu_);
  budget_->held_ -= bytes_;
  bytes_ = 0;
}

}  // namespace flatvpr::server
