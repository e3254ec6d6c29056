// A server-wide budget of bytes held by requests still arriving: uploads
// buffer a whole session and imports a whole map file before anything is
// stored, so together they could hold any amount of memory. Each upload or
// import holds a Reservation that grows with the bytes actually received
// (never with a size the client declared); a growth beyond the budget is
// ResourceExhausted and the stream ends, storing nothing. A Reservation
// returns its bytes when it is destroyed.
//
// Thread-safety: all methods may be called from any thread; one
// Reservation is used by one call.
#ifndef FLATVPR_SERVER_BYTE_BUDGET_H_
#define FLATVPR_SERVER_BYTE_BUDGET_H_

#include <cstdint>
#include <mutex>
#include <string>
#include <utility>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"

namespace flatvpr::server {

class ByteBudget {
 public:
  // `capacity` ≥ 1 bytes; `limit_name` names the setting in errors.
  ByteBudget(int64_t capacity, std::string limit_name)
      : capacity_(capacity), limit_name_(std::move(limit_name)) {}
  ByteBudget(const ByteBudget&) = delete;
  ByteBudget& operator=(const ByteBudget&) = delete;

  class Reservation {
   public:
    Reservation() = default;
    explicit Reservation(ByteBudget* budget) : budget_(budget) {}
    Reservation(Reservation&& other) noexcept
        : budget_(std::exchange(other.budget_, nullptr)), bytes_(std::exchange(other.bytes_, 0)) {}
    Reservation& operator=(Reservation&& other) noexcept;
    Reservation(const Reservation&) = delete;
    Reservation& operator=(const Reservation&) = delete;
    ~Reservation() { Release(); }

    // Holds `bytes` (≥ 0) more, or ResourceExhausted (nothing more held)
    // when the budget has not that much left.
    absl::Status Grow(int64_t bytes);
    // Holds at least `total` bytes in all (Grow by the difference).
    absl::Status GrowTo(int64_t total) { return total > bytes_ ? Grow(total - bytes_) : absl::OkStatus(); }
    int64_t bytes() const { return bytes_; }
    void Release();

   private:
    ByteBudget* budget_ = nullptr;
    int64_t bytes_ = 0;
  };

  Reservation Open() { return Reservation(this); }

  int64_t held() const {
    std::lock_guard<std::mutex> lock(mu_);
    return held_;
  }
  int64_t capacity() const { return capacity_; }

 private:
  const int64_t capacity_;
  const std::string limit_name_;
  mutable std::mutex mu_;
  int64_t held_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_BYTE_BUDGET_H_
