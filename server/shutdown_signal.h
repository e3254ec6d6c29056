// Waits for SIGTERM or SIGINT on a dedicated thread (sigwait), so that the
// handler may do anything — stop the gRPC server, cancel jobs, close the
// database — instead of the little that is async-signal-safe.
//
// BlockShutdownSignals() must run in main() before any other thread starts,
// so that every thread inherits the blocked mask and the signal is delivered
// to sigwait only.
//
// Thread-safety: Wait() is called once, from one thread.
#ifndef FLATVPR_SERVER_SHUTDOWN_SIGNAL_H_
#define FLATVPR_SERVER_SHUTDOWN_SIGNAL_H_

namespace flatvpr::server {

// Blocks SIGTERM and SIGINT in the calling thread (and threads it starts later).
void BlockShutdownSignals();

// Blocks until SIGTERM or SIGINT arrives; returns the signal number.
int WaitForShutdownSignal();

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_SHUTDOWN_SIGNAL_H_
