#include "service/job_events.h"

namespace mocap {

std::optional<JobEvent> JobEvents::Subscription::Next(std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait_for(lock, timeout, [this] { return closed_ || !queue_.empty(); });
  if (queue_.empty()) return std::nullopt;
  JobEvent e = std::move(queue_.front());
  queue_.pop_front();
  return e;
}

bool JobEvents::Subscription::closed() {
  std::lock_guard<std::mutex> lock(mutex_);
  return closed_;
}

void JobEvents::Subscription::Push(const JobEvent& event, size_t capacity) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return;
    // Drop the oldest intermediate event: the newest carries the whole current state.
    while (queue_.size() >= capacity) queue_.pop_front();
    queue_.push_back(event);
  }
  cv_.notify_one();
}

void JobEvents::Subscription::Close() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
  }
  cv_.notify_all();
}

std::shared_ptr<JobEvents::Subscription> JobEvents::Subscribe(const std::string& id) {
  auto sub = std::make_shared<Subscription>();
  std::lock_guard<std::mutex> lock(mutex_);
  if (closed_) {
    sub->Close();
    return sub;
  }
  // Forget subscriptions whose watchers are gone, so the map does not grow without bound.
  for (auto it = subs_.begin(); it != subs_.end();) {
    it = it->second.expired() ? subs_.erase(it) : std::next(it);
  }
  subs_.emplace(id, sub);
  return sub;
}

void JobEvents::Publish(const JobEvent& event) {
  std::vector<std::shared_ptr<Subscription>> targets;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto [begin, end] = subs_.equal_range(event.job.id);
    for (auto it = begin; it != end;) {
      if (auto sub = it->second.lock()) {
        targets.push_back(std::move(sub));
        ++it;
      } else {
        it = subs_.erase(it);
      }
    }
  }
  for (auto& sub : targets) sub->Push(event, capacity_);
}

void JobEvents::Close() {
  std::vector<std::shared_ptr<Subscription>> targets;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
    for (auto& [id, weak] : subs_) {
      if (auto sub = weak.lock()) targets.push_back(std::move(sub));
    }
    subs_.clear();
  }
  for (auto& sub : targets) sub->Close();
}

size_t JobEvents::subscribers() {
  std::lock_guard<std::mutex> lock(mutex_);
  size_t n = 0;
  for (auto& [id, weak] : subs_) n += weak.expired() ? 0 : 1;
  return n;
}

}  // namespace mocap
