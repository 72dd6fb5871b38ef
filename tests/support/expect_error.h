// Assertions on error values.
#pragma once

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "model/status.h"

namespace mocap::testing {

// Expects a failed status whose message contains each of `parts`; `what` names the case.
inline void ExpectError(const Status& status, const std::vector<std::string>& parts,
                        const std::string& what) {
  ASSERT_FALSE(status.ok()) << what << ": accepted";
  for (const std::string& part : parts) {
    EXPECT_NE(status.message().find(part), std::string::npos)
        << what << ": message '" << status.message() << "' does not name '" << part << "'";
  }
}

}  // namespace mocap::testing
