// Command-line flags shared by the commands that read a capture folder.
#pragma once

#include <string>
#include <vector>

#include "model/status.h"
#include "recon/capture/capture.h"
#include "recon/silhouette/frame_masks.h"

namespace CLI {
class App;
}

namespace mocap::cli {

struct CaptureFlags {
  std::string capture_dir;
  std::string frames;                // "A:B" (end exclusive), "A:", ":B", "A:B:STEP"
  std::vector<std::string> cameras;  // subset, default all
};

// Registers CAPTURE, --frames and --cameras on a subcommand.
void AddCaptureFlags(CLI::App* cmd, CaptureFlags* flags);

// Turns the flags into capture options ("--frames 10:20:2" -> first 10, end 20, step 2).
Result<CaptureOptions> ToCaptureOptions(const CaptureFlags& flags);

// Prints each warning to stderr as "WHO: warning: ...".
void PrintWarnings(const char* who, const std::vector<std::string>& warnings);

// Registers --masks-from auto|masks|images (default auto) on a subcommand.
void AddMasksFromFlag(CLI::App* cmd, std::string* value);
// The mask source a --masks-from value names (checked by the flag: anything else is auto).
MaskSource ToMaskSource(const std::string& value);

}  // namespace mocap::cli
