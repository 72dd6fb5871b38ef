// The server's own log: one timestamped line per event on standard error.
#pragma once

#include <string>

namespace mocap {

// "2024-05-01T12:00:00.123Z mocap serve: <line>", written whole even from several threads.
void ServiceLog(const std::string& line);
// The same timestamp, for job logs.
std::string LogTimestamp();

}  // namespace mocap
