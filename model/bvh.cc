#include "model/bvh.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <system_error>
#include <utility>

namespace mocap {

namespace {

constexpr double kDegToRad = kPi / 180.0;
// Decimals of written values: 5e-9 unit or degree, below 1e-8 m even in a file in metres.
constexpr int kDecimals = 8;

// ---------------------------------------------------------------------------------------------
// Lexing: whitespace-separated tokens with their 1-based line numbers; '{' and '}' are tokens of
// their own even when written against a word.

struct Token {
  std::string text;
  int line = 0;
};

std::vector<std::string> SplitLines(const std::string& text) {
  std::vector<std::string> lines;
  std::string current;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (c == '\n' || c == '\r') {
      lines.push_back(std::move(current));
      current.clear();
      if (c == '\r' && i + 1 < text.size() && text[i + 1] == '\n') ++i;
    } else {
      current.push_back(c);
    }
  }
  lines.push_back(std::move(current));
  return lines;
}

bool IsSpace(char c) { return c == ' ' || c == '\t' || c == '\f' || c == '\v'; }

std::vector<std::string> SplitWords(const std::string& line) {
  std::vector<std::string> words;
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && IsSpace(line[i])) ++i;
    if (i >= line.size()) break;
    if (line[i] == '{' || line[i] == '}') {
      words.emplace_back(1, line[i]);
      ++i;
      continue;
    }
    size_t j = i;
    while (j < line.size() && !IsSpace(line[j]) && line[j] != '{' && line[j] != '}') ++j;
    words.push_back(line.substr(i, j - i));
    i = j;
  }
  return words;
}

// A finite decimal number, as the whole of `word` (a leading '+' is accepted).
bool ParseDouble(const std::string& word, double* value) {
  const char* begin = word.data();
  const char* end = word.data() + word.size();
  if (begin != end && *begin == '+') ++begin;
  if (begin == end) return false;
  double v = 0.0;
  const std::from_chars_result r = std::from_chars(begin, end, v, std::chars_format::general);
  if (r.ec != std::errc() || r.ptr != end || !std::isfinite(v)) return false;
  *value = v;
  return true;
}

bool ParseInt(const std::string& word, long long* value) {
  const char* begin = word.data();
  const char* end = word.data() + word.size();
  if (begin != end && *begin == '+') ++begin;
  if (begin == end) return false;
  long long v = 0;
  const std::from_chars_result r = std::from_chars(begin, end, v);
  if (r.ec != std::errc() || r.ptr != end) return false;
  *value = v;
  return true;
}

bool ParseChannel(const std::string& word, BvhChannel* channel) {
  static const std::pair<const char*, BvhChannel> kNames[] = {
      {"Xposition", BvhChannel::kXposition}, {"Yposition", BvhChannel::kYposition},
      {"Zposition", BvhChannel::kZposition}, {"Xrotation", BvhChannel::kXrotation},
      {"Yrotation", BvhChannel::kYrotation}, {"Zrotation", BvhChannel::kZrotation}};
  for (const auto& [name, c] : kNames) {
    // Case-insensitive: some exporters write "XPOSITION" or "xrotation".
    if (word.size() == std::string(name).size() &&
        std::equal(word.begin(), word.end(), name, [](char a, char b) {
          return std::tolower(static_cast<unsigned char>(a)) ==
                 std::tolower(static_cast<unsigned char>(b));
        })) {
      *channel = c;
      return true;
    }
  }
  return false;
}

// Reads the hierarchy token by token; the motion section line by line.
class BvhParser {
 public:
  BvhParser(const std::string& text, std::string source)
      : lines_(SplitLines(text)), source_(std::move(source)) {}

  Result<BvhMotion> Parse() {
    MOCAP_RETURN_IF_ERROR(ParseHierarchy());
    MOCAP_RETURN_IF_ERROR(ParseMotion());
    return std::move(motion_);
  }

 private:
  Status Error(int line, const std::string& what) const {
    return InvalidArgument(source_ + ":" + std::to_string(line) + ": " + what);
  }
  Status Truncated(const std::string& expected) const {
    return DataLoss(source_ + ":" + std::to_string(static_cast<int>(lines_.size())) +
                    ": unexpected end of file: expected " + expected);
  }

  // Next token, moving over line ends; false at the end of the text.
  bool Next(Token* token) {
    while (line_ < static_cast<int>(lines_.size())) {
      if (word_ < static_cast<int>(words_.size())) {
        token->text = words_[word_++];
        token->line = line_ + 1;
        return true;
      }
      if (++line_ < static_cast<int>(lines_.size())) {
        words_ = SplitWords(lines_[line_]);
        word_ = 0;
      }
    }
    return false;
  }
  void Start() {
    line_ = 0;
    word_ = 0;
    words_ = lines_.empty() ? std::vector<std::string>() : SplitWords(lines_[0]);
  }

  Status Expect(const std::string& word, const std::string& context, Token* token = nullptr) {
    Token t;
    if (!Next(&t)) return Truncated("'" + word + "' " + context);
    if (t.text != word) {
      return Error(t.line, "expected '" + word + "' " + context + ", found '" + t.text + "'");
    }
    if (token) *token = t;
    return Status::Ok();
  }

  Status ReadNumber(const std::string& what, double* value) {
    Token t;
    if (!Next(&t)) return Truncated(what);
    if (!ParseDouble(t.text, value)) {
      return Error(t.line, "expected " + what + ", found '" + t.text + "'");
    }
    return Status::Ok();
  }

  Status ReadOffset(const std::string& owner, Vec3* offset) {
    for (int k = 0; k < 3; ++k) {
      MOCAP_RETURN_IF_ERROR(ReadNumber(
          "a number (OFFSET " + std::string(1, "xyz"[k]) + " of " + owner + ")", &(*offset)[k]));
    }
    return Status::Ok();
  }

  // The joint name: the rest of the line up to a '{'.
  Status ReadName(const Token& keyword, std::string* name) {
    const int line = keyword.line;
    std::string n;
    while (line_ + 1 == line && word_ < static_cast<int>(words_.size()) && words_[word_] != "{") {
      if (!n.empty()) n += ' ';
      n += words_[word_++];
    }
    if (n.empty()) return Error(line, "expected a joint name after " + keyword.text);
    *name = n;
    return Status::Ok();
  }

  Status ParseHierarchy() {
    Start();
    MOCAP_RETURN_IF_ERROR(Expect("HIERARCHY", "at the start of the file"));
    Token root;
    MOCAP_RETURN_IF_ERROR(Expect("ROOT", "after HIERARCHY", &root));
    std::string name;
    MOCAP_RETURN_IF_ERROR(ReadName(root, &name));
    MOCAP_RETURN_IF_ERROR(Expect("{", "after 'ROOT " + name + "'"));
    motion_.joints.push_back(BvhJoint{name, -1, Vec3::Zero(), {}, false, Vec3::Zero()});

    // The open blocks: a joint index, or kEndSite for an End Site of the joint below it.
    struct Block {
      int joint;
      bool end_site;
      bool has_offset;
      bool has_channels;
      int open_line;
    };
    std::vector<Block> stack = {{0, false, false, false, root.line}};
    while (!stack.empty()) {
      Block& top = stack.back();
      const std::string owner =
          (top.end_site ? "the End Site of '" : "joint '") + motion_.joints[top.joint].name + "'";
      Token t;
      if (!Next(&t)) return Truncated("'}' closing " + owner);
      if (t.text == "OFFSET") {
        if (top.has_offset) return Error(t.line, "a second OFFSET in " + owner);
        top.has_offset = true;
        BvhJoint& j = motion_.joints[top.joint];
        MOCAP_RETURN_IF_ERROR(ReadOffset(owner, top.end_site ? &j.end_site : &j.offset));
      } else if (t.text == "CHANNELS") {
        if (top.end_site) return Error(t.line, "an End Site has no CHANNELS");
        if (top.has_channels) return Error(t.line, "a second CHANNELS in " + owner);
        top.has_channels = true;
        Token count;
        if (!Next(&count)) return Truncated("the channel count of " + owner);
        long long n = 0;
        if (!ParseInt(count.text, &n) || n < 0 || n > 64) {
          return Error(count.line, "expected a channel count (0 to 64) for " + owner + ", found '" +
                                       count.text + "'");
        }
        for (long long k = 0; k < n; ++k) {
          Token c;
          if (!Next(&c)) return Truncated("channel " + std::to_string(k + 1) + " of " + owner);
          BvhChannel channel;
          if (!ParseChannel(c.text, &channel)) {
            return Error(c.line, "unknown channel '" + c.text + "' in " + owner +
                                     " (expected Xposition, Yposition, Zposition, Xrotation, "
                                     "Yrotation or Zrotation)");
          }
          motion_.joints[top.joint].channels.push_back(channel);
        }
      } else if (t.text == "JOINT") {
        if (top.end_site) return Error(t.line, "an End Site has no children");
        MOCAP_RETURN_IF_ERROR(ReadName(t, &name));
        MOCAP_RETURN_IF_ERROR(Expect("{", "after 'JOINT " + name + "'"));
        const int parent = top.joint;
        motion_.joints.push_back(BvhJoint{name, parent, Vec3::Zero(), {}, false, Vec3::Zero()});
        stack.push_back({motion_.num_joints() - 1, false, false, false, t.line});
      } else if (t.text == "End") {
        if (top.end_site) return Error(t.line, "an End Site has no children");
        MOCAP_RETURN_IF_ERROR(Expect("Site", "after 'End'"));
        // Some exporters name the End Site; the name is not kept.
        while (line_ + 1 == t.line && word_ < static_cast<int>(words_.size()) &&
               words_[word_] != "{") {
          ++word_;
        }
        BvhJoint& j = motion_.joints[top.joint];
        if (j.has_end_site) return Error(t.line, "a second End Site in " + owner);
        j.has_end_site = true;
        MOCAP_RETURN_IF_ERROR(Expect("{", "after 'End Site'"));
        const int joint = top.joint;
        stack.push_back({joint, true, false, false, t.line});
      } else if (t.text == "}") {
        if (!top.has_offset) return Error(t.line, owner + " has no OFFSET");
        stack.pop_back();
      } else if (t.text == "ROOT") {
        return Error(t.line, "a second ROOT is not supported");
      } else if (t.text == "MOTION") {
        return Error(t.line, "expected '}' closing " + owner + " (opened on line " +
                                 std::to_string(top.open_line) + ") before MOTION");
      } else {
        return Error(t.line, "expected OFFSET, CHANNELS, JOINT, End Site or '}' in " + owner +
                                 ", found '" + t.text + "'");
      }
    }
    return Status::Ok();
  }

  Status ParseMotion() {
    Token t;
    if (!Next(&t)) return Truncated("MOTION");
    if (t.text == "}") return Error(t.line, "unbalanced '}' after the hierarchy");
    if (t.text != "MOTION") {
      return Error(t.line, "expected MOTION after the hierarchy, found '" + t.text + "'");
    }
    // "Frames:" or "Frames :".
    if (!Next(&t)) return Truncated("'Frames:'");
    if (t.text == "Frames") {
      MOCAP_RETURN_IF_ERROR(Expect(":", "after 'Frames'"));
    } else if (t.text != "Frames:") {
      return Error(t.line, "expected 'Frames:', found '" + t.text + "'");
    }
    Token count;
    if (!Next(&count)) return Truncated("the frame count");
    long long frames = 0;
    if (!ParseInt(count.text, &frames) || frames < 0) {
      return Error(count.line, "expected a frame count, found '" + count.text + "'");
    }
    MOCAP_RETURN_IF_ERROR(Expect("Frame", "(the 'Frame Time:' line)"));
    if (!Next(&t)) return Truncated("'Time:'");
    if (t.text == "Time") {
      MOCAP_RETURN_IF_ERROR(Expect(":", "after 'Frame Time'"));
    } else if (t.text != "Time:") {
      return Error(t.line, "expected 'Time:' after 'Frame', found '" + t.text + "'");
    }
    Token ft;
    if (!Next(&ft)) return Truncated("the frame time");
    if (!ParseDouble(ft.text, &motion_.frame_time) || motion_.frame_time <= 0.0) {
      return Error(ft.line, "expected a positive frame time in seconds, found '" + ft.text + "'");
    }
    if (word_ < static_cast<int>(words_.size())) {
      return Error(ft.line, "unexpected '" + words_[word_] + "' after the frame time");
    }

    const int nc = motion_.num_channels();
    std::vector<double> values;
    long long read = 0;
    for (int l = ft.line; l < static_cast<int>(lines_.size()); ++l) {
      const std::vector<std::string> words = SplitWords(lines_[l]);
      if (words.empty()) continue;
      const int line = l + 1;
      if (read == frames) {
        return Error(line, "frame count mismatch: the header says " + std::to_string(frames) +
                               " frames but there are more frame lines");
      }
      if (static_cast<int>(words.size()) != nc) {
        return Error(line, "frame " + std::to_string(read + 1) + ": expected " +
                               std::to_string(nc) + " values (the hierarchy's channels), found " +
                               std::to_string(words.size()));
      }
      for (int k = 0; k < nc; ++k) {
        double v = 0.0;
        if (!ParseDouble(words[k], &v)) {
          return Error(line, "frame " + std::to_string(read + 1) + ", value " +
                                 std::to_string(k + 1) + ": expected a number, found '" + words[k] +
                                 "'");
        }
        values.push_back(v);
      }
      ++read;
    }
    if (read < frames && nc > 0) {
      return DataLoss(source_ + ":" + std::to_string(static_cast<int>(lines_.size())) +
                      ": truncated: the header says " + std::to_string(frames) +
                      " frames, the file has " + std::to_string(read));
    }
    if (nc == 0) read = frames;
    motion_.frames = BvhFrames::Zero(read, nc);
    if (nc > 0) {
      motion_.frames = Eigen::Map<const BvhFrames>(values.data(), read, nc);
    }
    return Status::Ok();
  }

  std::vector<std::string> lines_;
  std::string source_;
  int line_ = 0;  // 0-based index of the current line
  std::vector<std::string> words_;
  int word_ = 0;
  BvhMotion motion_;
};

// ---------------------------------------------------------------------------------------------
// Formatting.

std::string FormatFixed(double v, int decimals) {
  char buf[400];
  const std::to_chars_result r =
      std::to_chars(buf, buf + sizeof(buf), v, std::chars_format::fixed, decimals);
  if (r.ec != std::errc()) return "0";
  std::string s(buf, r.ptr);
  if (s.find('.') != std::string::npos) {
    while (!s.empty() && s.back() == '0') s.pop_back();
    if (!s.empty() && s.back() == '.') s.pop_back();
  }
  if (s == "-0" || s.empty()) s = "0";
  return s;
}

std::string FormatShortest(double v) {
  char buf[64];
  const std::to_chars_result r = std::to_chars(buf, buf + sizeof(buf), v);
  if (r.ec != std::errc()) return "0";
  return std::string(buf, r.ptr);
}

Eigen::Matrix4d Elementary(int axis, double degrees) {
  const double a = degrees * kDegToRad;
  const double c = std::cos(a), s = std::sin(a);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  switch (axis) {
    case 0:  // X
      m(1, 1) = c;
      m(1, 2) = -s;
      m(2, 1) = s;
      m(2, 2) = c;
      break;
    case 1:  // Y
      m(0, 0) = c;
      m(0, 2) = s;
      m(2, 0) = -s;
      m(2, 2) = c;
      break;
    default:  // Z
      m(0, 0) = c;
      m(0, 1) = -s;
      m(1, 0) = s;
      m(1, 1) = c;
      break;
  }
  return m;
}

std::string SanitizeName(const std::string& name, int index) {
  std::string s;
  for (char c : name) s.push_back(IsSpace(c) || c == '{' || c == '}' ? '_' : c);
  if (s.empty()) s = "joint" + std::to_string(index);
  return s;
}

// Depth-first order from the root, children in index order.
std::vector<int> DepthFirst(const std::vector<int>& parents) {
  const int n = static_cast<int>(parents.size());
  std::vector<std::vector<int>> children(n);
  for (int i = 1; i < n; ++i) children[parents[i]].push_back(i);
  std::vector<int> order;
  std::vector<int> stack = {0};
  while (!stack.empty()) {
    const int j = stack.back();
    stack.pop_back();
    order.push_back(j);
    for (auto it = children[j].rbegin(); it != children[j].rend(); ++it) stack.push_back(*it);
  }
  return order;
}

Status ParseRotationOrder(const std::string& order, std::array<int, 3>* axes) {
  if (order.size() != 3) {
    return InvalidArgument("rotation order '" + order + "': expected a permutation of XYZ");
  }
  bool used[3] = {false, false, false};
  for (int k = 0; k < 3; ++k) {
    const char c = static_cast<char>(std::toupper(static_cast<unsigned char>(order[k])));
    if (c < 'X' || c > 'Z' || used[c - 'X']) {
      return InvalidArgument("rotation order '" + order + "': expected a permutation of XYZ");
    }
    used[c - 'X'] = true;
    (*axes)[k] = c - 'X';
  }
  return Status::Ok();
}

double WrapNear(double angle, double reference) {
  return angle + 2.0 * kPi * std::round((reference - angle) / (2.0 * kPi));
}

}  // namespace

// -----------------------------------------------------------------------------------------------

const char* BvhChannelName(BvhChannel channel) {
  switch (channel) {
    case BvhChannel::kXposition:
      return "Xposition";
    case BvhChannel::kYposition:
      return "Yposition";
    case BvhChannel::kZposition:
      return "Zposition";
    case BvhChannel::kXrotation:
      return "Xrotation";
    case BvhChannel::kYrotation:
      return "Yrotation";
    case BvhChannel::kZrotation:
      return "Zrotation";
  }
  return "?";
}

bool IsPositionChannel(BvhChannel channel) {
  return channel == BvhChannel::kXposition || channel == BvhChannel::kYposition ||
         channel == BvhChannel::kZposition;
}

int BvhChannelAxis(BvhChannel channel) {
  switch (channel) {
    case BvhChannel::kXposition:
    case BvhChannel::kXrotation:
      return 0;
    case BvhChannel::kYposition:
    case BvhChannel::kYrotation:
      return 1;
    case BvhChannel::kZposition:
    case BvhChannel::kZrotation:
      return 2;
  }
  return 0;
}

int BvhMotion::num_channels() const {
  int n = 0;
  for (const BvhJoint& j : joints) n += static_cast<int>(j.channels.size());
  return n;
}

std::vector<int> BvhMotion::ChannelOffsets() const {
  std::vector<int> offsets;
  offsets.reserve(joints.size());
  int n = 0;
  for (const BvhJoint& j : joints) {
    offsets.push_back(n);
    n += static_cast<int>(j.channels.size());
  }
  return offsets;
}

int BvhMotion::Find(const std::string& name) const {
  for (int i = 0; i < num_joints(); ++i) {
    if (joints[i].name == name) return i;
  }
  return -1;
}

std::vector<int> BvhMotion::Children(int joint) const {
  std::vector<int> c;
  for (int i = 0; i < num_joints(); ++i) {
    if (joints[i].parent == joint) c.push_back(i);
  }
  return c;
}

std::vector<int> BvhMotion::EndSiteJoints() const {
  std::vector<int> e;
  for (int i = 0; i < num_joints(); ++i) {
    if (joints[i].has_end_site) e.push_back(i);
  }
  return e;
}

Status BvhMotion::Validate() const {
  if (joints.empty()) return InvalidArgument("BVH motion: no joints");
  for (int i = 0; i < num_joints(); ++i) {
    const BvhJoint& j = joints[i];
    const std::string where = "BVH motion: joint " + std::to_string(i) + " '" + j.name + "'";
    if (j.name.empty()) return InvalidArgument(where + ": empty name");
    if (i == 0 && j.parent != -1)
      return InvalidArgument(where + ": the first joint must be the root");
    if (i > 0 && (j.parent < 0 || j.parent >= i)) {
      return InvalidArgument(where + ": parent " + std::to_string(j.parent) +
                             " must be an earlier joint");
    }
    if (!j.offset.allFinite() || !j.end_site.allFinite()) {
      return InvalidArgument(where + ": offset is not finite");
    }
  }
  if (!(frame_time > 0.0) || !std::isfinite(frame_time)) {
    return InvalidArgument("BVH motion: frame time " + std::to_string(frame_time) +
                           " s is not positive");
  }
  if (frames.cols() != num_channels()) {
    return InvalidArgument("BVH motion: frames have " + std::to_string(frames.cols()) +
                           " columns, the joints " + std::to_string(num_channels()) + " channels");
  }
  if (!frames.allFinite()) return InvalidArgument("BVH motion: frames hold non-finite values");
  return Status::Ok();
}

Result<BvhMotion> ParseBvh(const std::string& text, const std::string& source_name) {
  BvhParser parser(text, source_name);
  return parser.Parse();
}

Result<BvhMotion> ReadBvh(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(path.string() + ": cannot open the BVH file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return DataLoss(path.string() + ": read error");
  return ParseBvh(ss.str(), path.string());
}

std::string FormatBvh(const BvhMotion& motion) {
  if (!motion.Validate().ok()) return std::string();
  std::string out = "HIERARCHY\n";
  std::vector<int> parents;
  for (const BvhJoint& j : motion.joints) parents.push_back(j.parent);
  const std::vector<int> order = DepthFirst(parents);
  std::vector<int> depth(motion.num_joints(), 0);
  for (int i = 1; i < motion.num_joints(); ++i) depth[i] = depth[parents[i]] + 1;
  auto offset_text = [](const Vec3& v) {
    return FormatFixed(v.x(), kDecimals) + " " + FormatFixed(v.y(), kDecimals) + " " +
           FormatFixed(v.z(), kDecimals);
  };
  // Closes the blocks of joints deeper than `d` on the way from the previous joint.
  std::vector<int> open;
  auto close_to = [&](int d) {
    while (!open.empty() && depth[open.back()] >= d) {
      out += std::string(depth[open.back()], '\t') + "}\n";
      open.pop_back();
    }
  };
  for (int j : order) {
    const BvhJoint& joint = motion.joints[j];
    close_to(depth[j]);
    const std::string tab(depth[j], '\t');
    out += tab + (j == 0 ? "ROOT " : "JOINT ") + SanitizeName(joint.name, j) + "\n";
    out += tab + "{\n";
    out += tab + "\tOFFSET " + offset_text(joint.offset) + "\n";
    out += tab + "\tCHANNELS " + std::to_string(joint.channels.size());
    for (BvhChannel c : joint.channels) out += std::string(" ") + BvhChannelName(c);
    out += "\n";
    if (joint.has_end_site) {
      out += tab + "\tEnd Site\n" + tab + "\t{\n";
      out += tab + "\t\tOFFSET " + offset_text(joint.end_site) + "\n";
      out += tab + "\t}\n";
    }
    open.push_back(j);
  }
  close_to(0);
  out += "MOTION\n";
  out += "Frames: " + std::to_string(motion.num_frames()) + "\n";
  out += "Frame Time: " + FormatShortest(motion.frame_time) + "\n";
  const std::vector<int> first = motion.ChannelOffsets();
  for (int f = 0; f < motion.num_frames(); ++f) {
    std::string line;
    for (int j : order) {
      for (size_t k = 0; k < motion.joints[j].channels.size(); ++k) {
        if (!line.empty()) line += ' ';
        line += FormatFixed(motion.frames(f, first[j] + static_cast<int>(k)), kDecimals);
      }
    }
    out += line + "\n";
  }
  return out;
}

Status WriteBvh(const BvhMotion& motion, const std::filesystem::path& path) {
  MOCAP_RETURN_IF_ERROR(motion.Validate().WithContext(path.string()));
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return NotFound(path.string() + ": cannot open for writing");
  const std::string text = FormatBvh(motion);
  out.write(text.data(), static_cast<std::streamsize>(text.size()));
  out.close();
  if (!out) return DataLoss(path.string() + ": write error");
  return Status::Ok();
}

std::vector<Eigen::Matrix4d> BvhGlobalTransforms(const BvhMotion& motion, int frame) {
  if (frame < 0 || frame >= motion.num_frames() || motion.frames.cols() != motion.num_channels()) {
    return {};
  }
  const std::vector<int> first = motion.ChannelOffsets();
  std::vector<Eigen::Matrix4d> global(motion.num_joints());
  for (int j = 0; j < motion.num_joints(); ++j) {
    const BvhJoint& joint = motion.joints[j];
    Eigen::Vector3d t = joint.offset;
    Eigen::Matrix4d rotation = Eigen::Matrix4d::Identity();
    for (size_t k = 0; k < joint.channels.size(); ++k) {
      const double v = motion.frames(frame, first[j] + static_cast<int>(k));
      const int axis = BvhChannelAxis(joint.channels[k]);
      if (IsPositionChannel(joint.channels[k])) {
        t[axis] += v;
      } else {
        rotation = rotation * Elementary(axis, v);
      }
    }
    Eigen::Matrix4d translate = Eigen::Matrix4d::Identity();
    translate.block<3, 1>(0, 3) = t;
    const Eigen::Matrix4d local = translate * rotation;
    // Parents come first; an invalid parent index is treated as the root's frame.
    const bool has_parent = joint.parent >= 0 && joint.parent < j;
    global[j] = has_parent ? Eigen::Matrix4d(global[joint.parent] * local) : local;
  }
  return global;
}

Points3 BvhJointPositions(const BvhMotion& motion, int frame) {
  const std::vector<Eigen::Matrix4d> g = BvhGlobalTransforms(motion, frame);
  Points3 p(g.size(), 3);
  for (size_t j = 0; j < g.size(); ++j) {
    p.row(static_cast<int>(j)) = g[j].block<3, 1>(0, 3).transpose();
  }
  return p;
}

Points3 BvhEndSitePositions(const BvhMotion& motion, int frame) {
  const std::vector<Eigen::Matrix4d> g = BvhGlobalTransforms(motion, frame);
  if (g.empty()) return Points3(0, 3);
  const std::vector<int> ends = motion.EndSiteJoints();
  Points3 p(ends.size(), 3);
  for (size_t k = 0; k < ends.size(); ++k) {
    const Eigen::Vector4d local(motion.joints[ends[k]].end_site.x(),
                                motion.joints[ends[k]].end_site.y(),
                                motion.joints[ends[k]].end_site.z(), 1.0);
    p.row(static_cast<int>(k)) = (g[ends[k]] * local).head<3>().transpose();
  }
  return p;
}

Points3 BvhRestPositions(const BvhMotion& motion) {
  Points3 p(motion.num_joints(), 3);
  for (int j = 0; j < motion.num_joints(); ++j) {
    const int parent = motion.joints[j].parent;
    const Vec3 base = (parent >= 0 && parent < j) ? Vec3(p.row(parent).transpose()) : Vec3::Zero();
    p.row(j) = (base + motion.joints[j].offset).transpose();
  }
  return p;
}

Mat3 WorldFromBvhAxes(bool y_up_to_z_up) {
  if (!y_up_to_z_up) return Mat3::Identity();
  Mat3 a;
  a << 1, 0, 0,  //
      0, 0, -1,  //
      0, 1, 0;
  return a;
}

double EstimateBvhUnit(const BvhMotion& motion, bool y_up) {
  const int up = y_up ? 1 : 2;
  const Points3 rest = BvhRestPositions(motion);
  double lo = std::numeric_limits<double>::infinity();
  double hi = -lo;
  for (int j = 0; j < motion.num_joints(); ++j) {
    lo = std::min(lo, rest(j, up));
    hi = std::max(hi, rest(j, up));
    if (motion.joints[j].has_end_site) {
      const double e = rest(j, up) + motion.joints[j].end_site[up];
      lo = std::min(lo, e);
      hi = std::max(hi, e);
    }
  }
  const double height = hi - lo;
  if (!(height > 0.0) || !std::isfinite(height)) return 0.01;
  static const double kUnits[] = {1.0, 0.1, 0.0564, 0.0254, 0.01, 0.001};
  constexpr double kTypicalHeight = 1.55;  // metres, the rest pose's joint-to-joint height
  double best = kUnits[0];
  double best_error = std::numeric_limits<double>::infinity();
  for (double u : kUnits) {
    const double e = std::abs(std::log(height * u / kTypicalHeight));
    if (e < best_error) {
      best_error = e;
      best = u;
    }
  }
  return best;
}

Status BvhImportOptions::Validate() const {
  if (!(scale >= 0.0) || !std::isfinite(scale)) {
    return InvalidArgument("BVH import: scale " + std::to_string(scale) +
                           " m per unit must be positive (or 0 to estimate it)");
  }
  return Status::Ok();
}

Result<BvhSkeletonMotion> BvhToSkeleton(const BvhMotion& motion, const BvhImportOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_RETURN_IF_ERROR(motion.Validate());
  BvhSkeletonMotion out;
  out.scale = options.scale > 0.0 ? options.scale : EstimateBvhUnit(motion, options.y_up_to_z_up);
  out.fps = 1.0 / motion.frame_time;
  const Mat3 A = WorldFromBvhAxes(options.y_up_to_z_up);
  const double s = out.scale;
  const std::vector<int> first = motion.ChannelOffsets();
  const int nf = motion.num_frames();

  std::set<std::string> names;
  for (const BvhJoint& j : motion.joints) {
    if (!names.insert(j.name).second) {
      return InvalidArgument("BVH joint name '" + j.name +
                             "' is used twice; our skeletons need unique names");
    }
  }

  // Per joint: the columns of its rotation channels and their axes.
  struct Columns {
    std::vector<int> rotation_columns;
    std::vector<int> rotation_axes;
    int position_columns[3] = {-1, -1, -1};
  };
  std::vector<Columns> columns(motion.num_joints());
  for (int j = 0; j < motion.num_joints(); ++j) {
    const BvhJoint& joint = motion.joints[j];
    Columns& c = columns[j];
    Vec3 folded = Vec3::Zero();
    for (size_t k = 0; k < joint.channels.size(); ++k) {
      const int col = first[j] + static_cast<int>(k);
      const int axis = BvhChannelAxis(joint.channels[k]);
      if (!IsPositionChannel(joint.channels[k])) {
        c.rotation_columns.push_back(col);
        c.rotation_axes.push_back(axis);
        continue;
      }
      if (j == 0) {
        if (c.position_columns[axis] >= 0) {
          return InvalidArgument("BVH root '" + joint.name + "' has two " +
                                 BvhChannelName(joint.channels[k]) + " channels");
        }
        c.position_columns[axis] = col;
        continue;
      }
      // A non-root position channel: constant ones move the joint's offset.
      const double v0 = nf > 0 ? motion.frames(0, col) : 0.0;
      for (int f = 1; f < nf; ++f) {
        if (std::abs(motion.frames(f, col) - v0) > 1e-9 * (1.0 + std::abs(v0))) {
          return InvalidArgument(
              "BVH joint '" + joint.name + "': channel " + BvhChannelName(joint.channels[k]) +
              " is animated (frame 1: " + std::to_string(v0) + ", frame " + std::to_string(f + 1) +
              ": " + std::to_string(motion.frames(f, col)) +
              "); only the root may translate in our skeletons");
        }
      }
      folded[axis] += v0;
    }
    if (c.rotation_columns.size() > 3) {
      return InvalidArgument("BVH joint '" + joint.name + "' has " +
                             std::to_string(c.rotation_columns.size()) +
                             " rotation channels; at most 3 are supported");
    }

    Joint out_joint;
    out_joint.name = joint.name;
    out_joint.parent = joint.parent;
    out_joint.offset = s * (A * (joint.offset + folded));
    const int nr = static_cast<int>(c.rotation_columns.size());
    std::vector<int> axes = c.rotation_axes;
    if (j == 0) {
      out_joint.type = JointType::kFree;
      // Complete the root's rotation axes with unused coordinate axes (their angles stay 0).
      for (int a = 0; a < 3 && axes.size() < 3; ++a) {
        if (std::find(axes.begin(), axes.end(), a) == axes.end()) axes.push_back(a);
      }
    } else if (nr == 3) {
      out_joint.type = JointType::kBall;
    } else if (nr == 2) {
      out_joint.type = JointType::kUniversal;
    } else {
      out_joint.type = JointType::kHinge;
      if (nr == 0) {
        axes = {0};
        out_joint.lower = {0.0};
        out_joint.upper = {0.0};
      }
    }
    for (size_t k = 0; k < axes.size(); ++k) {
      out_joint.axes.push_back(A * Vec3::Unit(axes[k]));
      out_joint.dof_names.push_back(std::string(1, "XYZ"[axes[k]]) +
                                    (static_cast<int>(k) < nr ? "rotation" : "rotation_unused"));
    }
    out.skeleton.AddJoint(std::move(out_joint));
  }
  for (int j : motion.EndSiteJoints()) {
    out.skeleton.AddSite({motion.joints[j].name + "_end", j, s * (A * motion.joints[j].end_site)});
  }
  MOCAP_RETURN_IF_ERROR(out.skeleton.Validate().WithContext("BVH skeleton"));

  out.poses.reserve(nf);
  for (int f = 0; f < nf; ++f) {
    Eigen::VectorXd q = Eigen::VectorXd::Zero(out.skeleton.num_dofs());
    for (int j = 0; j < motion.num_joints(); ++j) {
      int d = out.skeleton.dof_offset(j);
      const Columns& c = columns[j];
      if (j == 0) {
        Vec3 t = Vec3::Zero();
        for (int a = 0; a < 3; ++a) {
          if (c.position_columns[a] >= 0) t[a] = motion.frames(f, c.position_columns[a]);
        }
        q.segment<3>(d) = s * (A * t);
        d += 3;
      }
      for (size_t k = 0; k < c.rotation_columns.size(); ++k) {
        q[d + static_cast<int>(k)] = motion.frames(f, c.rotation_columns[k]) * kDegToRad;
      }
    }
    out.poses.push_back(std::move(q));
  }
  return out;
}

Status BvhExportOptions::Validate() const {
  if (!(units_per_metre > 0.0) || !std::isfinite(units_per_metre)) {
    return InvalidArgument("BVH export: units_per_metre " + std::to_string(units_per_metre) +
                           " must be positive");
  }
  std::array<int, 3> axes;
  return ParseRotationOrder(rotation_order, &axes).WithContext("BVH export");
}

Mat3 RotationFromEuler(const Vec3& angles, const std::array<int, 3>& axes) {
  Mat3 r = Mat3::Identity();
  for (int k = 0; k < 3; ++k) r = r * AxisAngle(Vec3::Unit(axes[k]), angles[k]);
  return r;
}

Vec3 EulerFromRotation(const Mat3& R, const std::array<int, 3>& axes, const Vec3* previous) {
  const int i = axes[0], j = axes[1], k = axes[2];
  // +1 for cyclic orders (XYZ, YZX, ZXY), -1 for the others.
  const double s = ((j - i + 3) % 3 == 1) ? 1.0 : -1.0;
  const double sb = s * R(i, k);
  const double cb = std::hypot(R(i, i), R(i, j));
  Vec3 e;
  e[1] = std::atan2(sb, cb);
  if (cb > 1e-9) {
    e[0] = std::atan2(-s * R(j, k), R(k, k));
    e[2] = std::atan2(-s * R(i, j), R(i, i));
  } else {
    // Gimbal lock: only a + c (or a - c) is defined; keep c at its previous value (or 0) and
    // solve a from R * R_k(c)^T = R_i(a) * R_j(b).
    e[2] = previous ? (*previous)[2] : 0.0;
    const Mat3 m = R * AxisAngle(Vec3::Unit(k), e[2]).transpose();
    e[0] = std::atan2(s * m(k, j), m(j, j));
  }
  if (!previous) return e;
  // The other triple of the same rotation is (a + pi, pi - b, c + pi); of both, with each angle
  // moved by whole turns, take the closest to the previous angles.
  const Vec3 alt(e[0] + kPi, kPi - e[1], e[2] + kPi);
  Vec3 best = e;
  double best_d = std::numeric_limits<double>::infinity();
  for (const Vec3& cand : {e, alt}) {
    Vec3 w;
    for (int a = 0; a < 3; ++a) w[a] = WrapNear(cand[a], (*previous)[a]);
    const double d = (w - *previous).squaredNorm();
    if (d < best_d) {
      best_d = d;
      best = w;
    }
  }
  return best;
}

Result<BvhMotion> SkeletonToBvh(const Skeleton& skeleton, const std::vector<Eigen::VectorXd>& poses,
                                double fps, const BvhExportOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_RETURN_IF_ERROR(skeleton.Validate());
  if (!(fps > 0.0) || !std::isfinite(fps)) {
    return InvalidArgument("BVH export: fps " + std::to_string(fps) + " must be positive");
  }
  for (size_t f = 0; f < poses.size(); ++f) {
    if (poses[f].size() != skeleton.num_dofs() || !poses[f].allFinite()) {
      return InvalidArgument("BVH export: pose " + std::to_string(f) + " has " +
                             std::to_string(poses[f].size()) + " finite entries of " +
                             std::to_string(skeleton.num_dofs()) + " needed");
    }
  }
  std::array<int, 3> order;
  MOCAP_RETURN_IF_ERROR(ParseRotationOrder(options.rotation_order, &order));
  const Mat3 file_from_world = WorldFromBvhAxes(options.up == BvhUpAxis::kY).transpose();
  const double u = options.units_per_metre;

  // Joints depth first; new index of each skeleton joint.
  std::vector<int> parents;
  for (const Joint& j : skeleton.joints()) parents.push_back(j.parent);
  const std::vector<int> order_dfs = DepthFirst(parents);
  const int nj = skeleton.num_joints();
  std::vector<int> new_index(nj);
  for (int n = 0; n < nj; ++n) new_index[order_dfs[n]] = n;

  const BvhChannel rotation_channel[3] = {BvhChannel::kXrotation, BvhChannel::kYrotation,
                                          BvhChannel::kZrotation};
  BvhMotion motion;
  motion.frame_time = 1.0 / fps;
  std::set<std::string> used_names;
  for (int n = 0; n < nj; ++n) {
    const int i = order_dfs[n];
    const Joint& joint = skeleton.joint(i);
    BvhJoint b;
    b.name = SanitizeName(joint.name, i);
    // Sanitising may merge names ("a b" and "a_b"): keep them unique.
    for (int k = 2; !used_names.insert(b.name).second; ++k) {
      b.name = SanitizeName(joint.name, i) + "_" + std::to_string(k);
    }
    b.parent = joint.parent < 0 ? -1 : new_index[joint.parent];
    b.offset = i == 0 ? Vec3::Zero() : Vec3(u * (file_from_world * joint.offset));
    if (i == 0) {
      b.channels = {BvhChannel::kXposition, BvhChannel::kYposition, BvhChannel::kZposition};
    }
    for (int k = 0; k < 3; ++k) b.channels.push_back(rotation_channel[order[k]]);
    if (skeleton.Children(i).empty()) {
      b.has_end_site = true;
      Vec3 end = Vec3::Zero();
      bool found = false;
      for (const Site& site : skeleton.sites()) {
        if (site.joint == i) {
          end = site.offset;
          found = true;
          break;
        }
      }
      if (!found) end = joint.offset.norm() > 1e-9 ? Vec3(0.25 * joint.offset) : Vec3(0, 0, 0.05);
      b.end_site = u * (file_from_world * end);
    }
    motion.joints.push_back(std::move(b));
  }

  const int nc = motion.num_channels();
  motion.frames = BvhFrames::Zero(static_cast<int>(poses.size()), nc);
  const std::vector<int> first = motion.ChannelOffsets();
  std::vector<Vec3> previous(nj, Vec3::Zero());
  for (size_t f = 0; f < poses.size(); ++f) {
    const Eigen::VectorXd& q = poses[f];
    for (int i = 0; i < nj; ++i) {
      const Joint& joint = skeleton.joint(i);
      int d = skeleton.dof_offset(i);
      const int col0 = first[new_index[i]];
      int col = col0;
      if (joint.type == JointType::kFree) {
        const Vec3 position = u * (file_from_world * (joint.offset + q.segment<3>(d)));
        for (int a = 0; a < 3; ++a) motion.frames(f, col++) = position[a];
        d += 3;
      }
      Mat3 local = Mat3::Identity();
      for (size_t k = 0; k < joint.axes.size(); ++k) {
        local = local * AxisAngle(joint.axes[k], q[d + static_cast<int>(k)]);
      }
      const Mat3 local_in_file = file_from_world * local * file_from_world.transpose();
      const Vec3 e = EulerFromRotation(local_in_file, order, f > 0 ? &previous[i] : nullptr);
      previous[i] = e;
      for (int k = 0; k < 3; ++k) motion.frames(f, col++) = e[k] / kDegToRad;
    }
  }
  return motion;
}

}  // namespace mocap
