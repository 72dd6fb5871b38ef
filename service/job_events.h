// In-process fan-out of job events from the workers (and from cancellations) to the WatchJob
// streams. A subscription is a bounded queue: a watcher that falls behind loses intermediate
// progress events, never the last one, and never slows a worker down.
#pragma once

#include <chrono>
#include <condition_variable>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "service/job.h"

namespace mocap {

struct JobEvent {
  JobRecord job;        // the job after the event
  std::string log;      // a line the job logged, or empty
};

class JobEvents {
 public:
  class Subscription {
   public:
    // The next event, or nullopt after `timeout` or once the hub is closed (see closed()).
    std::optional<JobEvent> Next(std::chrono::milliseconds timeout);
    bool closed();

   private:
    friend class JobEvents;
    void Push(const JobEvent& event, size_t capacity);
    void Close();

    std::mutex mutex_;
    std::condition_variable cv_;
    std::deque<JobEvent> queue_;  // guarded by mutex_
    bool closed_ = false;         // guarded by mutex_
  };

  explicit JobEvents(size_t capacity = 256) : capacity_(capacity) {}

  // Subscribes to the events of job `id`; the subscription ends when the pointer is released.
  std::shared_ptr<Subscription> Subscribe(const std::string& id);
  void Publish(const JobEvent& event);
  // Wakes and ends every subscription (at shutdown); later subscriptions start closed.
  void Close();
  // Live subscriptions, for tests and status.
  size_t subscribers();

 private:
  const size_t capacity_;
  std::mutex mutex_;
  std::multimap<std::string, std::weak_ptr<Subscription>> subs_;  // guarded by mutex_
  bool closed_ = false;                                          // guarded by mutex_
};

}  // namespace mocap
