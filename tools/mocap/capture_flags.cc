#include "tools/mocap/capture_flags.h"

#include <CLI/CLI.hpp>

#include <iostream>
#include <sstream>

namespace mocap::cli {

void AddCaptureFlags(CLI::App* cmd, CaptureFlags* f) {
  cmd->add_option("CAPTURE", f->capture_dir, "capture folder (intri.yml, extri.yml, images/...)")
      ->required();
  cmd->add_option("--frames", f->frames, "frame range A:B (B exclusive) or A:B:STEP");
  cmd->add_option("--cameras", f->cameras, "cameras to use (default all)")->delimiter(',');
}

void AddMasksFromFlag(CLI::App* cmd, std::string* value) {
  cmd->add_option("--masks-from", *value,
                  "masks: the capture's masks/; images: silhouettes from the images; auto: masks/ "
                  "when present")
      ->check(CLI::IsMember({"auto", "masks", "images"}))
      ->capture_default_str();
}

MaskSource ToMaskSource(const std::string& value) {
  if (value == "masks") return MaskSource::kMasks;
  if (value == "images") return MaskSource::kImages;
  return MaskSource::kAuto;
}

void PrintWarnings(const char* who, const std::vector<std::string>& warnings) {
  for (const std::string& w : warnings) std::cerr << who << ": warning: " << w << "\n";
}

Result<CaptureOptions> ToCaptureOptions(const CaptureFlags& f) {
  CaptureOptions o;
  o.cameras = f.cameras;
  if (!f.frames.empty()) {
    std::vector<std::string> parts;
    std::stringstream ss(f.frames);
    std::string item;
    while (std::getline(ss, item, ':')) parts.push_back(item);
    if (f.frames.back() == ':') parts.push_back("");
    if (parts.size() < 2 || parts.size() > 3) {
      return InvalidArgument("--frames " + f.frames + ": expected A:B or A:B:STEP");
    }
    int* fields[] = {&o.first_frame, &o.end_frame, &o.frame_step};
    for (size_t i = 0; i < parts.size(); ++i) {
      if (parts[i].empty()) continue;
      try {
        size_t used = 0;
        *fields[i] = std::stoi(parts[i], &used);
        if (used != parts[i].size()) throw std::invalid_argument(parts[i]);
      } catch (const std::exception&) {
        return InvalidArgument("--frames " + f.frames + ": '" + parts[i] +
                               "' is not a whole number");
      }
    }
  }
  MOCAP_RETURN_IF_ERROR(o.Validate().WithContext("--frames/--cameras"));
  return o;
}

}  // namespace mocap::cli
