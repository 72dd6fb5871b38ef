#include "recon/camera/calibration_import.h"

#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <system_error>
#include <utility>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <nlohmann/json.hpp>
#include <opencv2/videoio.hpp>

#include "recon/camera/calibration_io.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;

// Full precision, for writers.
std::string Exact(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  std::string out = s.str();
  if (out.find_first_of(".eEn") == std::string::npos) out += ".0";
  return out;
}

// "file: camera c: field: " — the prefix of every message about one field.
std::string Where(const fs::path& file, const std::string& camera, const std::string& field) {
  std::string s = file.string() + ": ";
  if (!camera.empty()) s += "camera " + camera + ": ";
  if (!field.empty()) s += field + ": ";
  return s;
}

Result<std::string> ReadText(const fs::path& file) {
  std::error_code ec;
  if (!fs::exists(file, ec)) return NotFound(file.string() + ": file does not exist");
  if (!fs::is_regular_file(file, ec)) return InvalidArgument(file.string() + ": not a file");
  std::ifstream in(file, std::ios::binary);
  if (!in) return DataLoss(file.string() + ": cannot be opened");
  std::ostringstream content;
  content << in.rdbuf();
  if (in.bad()) return DataLoss(file.string() + ": cannot be read");
  return content.str();
}

// A number that is the whole of `text` (surrounding blanks allowed) and finite.
bool ParseDouble(const std::string& text, double* value) {
  const char* begin = text.c_str();
  while (*begin != '\0' && std::isspace(static_cast<unsigned char>(*begin))) ++begin;
  if (*begin == '\0') return false;
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(begin, &end);
  if (end == begin || errno == ERANGE) return false;
  while (*end != '\0' && std::isspace(static_cast<unsigned char>(*end))) ++end;
  if (*end != '\0' || !std::isfinite(v)) return false;
  *value = v;
  return true;
}

// The nearest rotation to `m` when m^T m = I within `tolerance` (largest absolute element error)
// and det m > 0; otherwise an error with the prefix `where`.
Result<Mat3> SnapRotation(const Mat3& m, double tolerance, const std::string& where) {
  if (!m.array().isFinite().all()) return InvalidArgument(where + "not finite");
  const double error = (m.transpose() * m - Mat3::Identity()).cwiseAbs().maxCoeff();
  if (!(error <= tolerance)) {
    return InvalidArgument(where + "not a rotation: largest |R^T R - I| element is " +
                           FormatNumber(error) + " (expected at most " + FormatNumber(tolerance) +
                           ")");
  }
  if (!(m.determinant() > 0.0)) {
    return InvalidArgument(where + "determinant is " + FormatNumber(m.determinant()) +
                           " (expected +1: a rotation, not a reflection)");
  }
  const Eigen::JacobiSVD<Mat3> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  return Mat3(svd.matrixU() * svd.matrixV().transpose());
}

Status ValidateCamera(const Camera& cam, const fs::path& file) {
  const Status s = cam.Validate();
  if (!s.ok()) return s.WithContext(file.string());
  return Status::Ok();
}

Status CheckTolerance(double tolerance, const std::string& owner) {
  if (!(tolerance > 0.0) || !std::isfinite(tolerance)) {
    return InvalidArgument(owner + ".rotation_tolerance: " + FormatNumber(tolerance) +
                           " (expected a positive finite number)");
  }
  return Status::Ok();
}

// ------------------------------------------------------------------------------------------------
// XML: elements with attributes, enough for Qualisys files. Text content is ignored.

struct XmlElement {
  std::string name;
  std::map<std::string, std::string> attributes;
  std::vector<std::unique_ptr<XmlElement>> children;
  int line = 0;

  // The first child named `child`, or nullptr.
  const XmlElement* Child(const std::string& child) const {
    for (const auto& c : children) {
      if (c->name == child) return c.get();
    }
    return nullptr;
  }
};

class XmlParser {
 public:
  XmlParser(const std::string& text, const fs::path& file) : text_(text), file_(file) {}

  // The root element.
  Result<std::unique_ptr<XmlElement>> Parse() {
    std::unique_ptr<XmlElement> root;
    std::vector<XmlElement*> open;
    while (pos_ < text_.size()) {
      const size_t lt = text_.find('<', pos_);
      if (lt == std::string::npos) break;
      Advance(lt);
      if (StartsWith("<?")) {
        MOCAP_RETURN_IF_ERROR(SkipPast("?>", "'?>' closing the declaration"));
      } else if (StartsWith("<!--")) {
        MOCAP_RETURN_IF_ERROR(SkipPast("-->", "'-->' closing the comment"));
      } else if (StartsWith("<![CDATA[")) {
        MOCAP_RETURN_IF_ERROR(SkipPast("]]>", "']]>' closing the CDATA section"));
      } else if (StartsWith("<!")) {
        MOCAP_RETURN_IF_ERROR(SkipPast(">", "'>' closing the declaration"));
      } else if (StartsWith("</")) {
        Advance(pos_ + 2);
        const std::string name = ReadName();
        SkipSpace();
        if (pos_ >= text_.size() || text_[pos_] != '>')
          return Error("expected '>' after </" + name);
        Advance(pos_ + 1);
        if (open.empty() || open.back()->name != name) {
          return Error("closing tag </" + name + "> does not match " +
                       (open.empty() ? std::string("any open element")
                                     : "<" + open.back()->name + "> opened on line " +
                                           std::to_string(open.back()->line)));
        }
        open.pop_back();
      } else {
        auto element = std::make_unique<XmlElement>();
        element->line = line_;
        Advance(pos_ + 1);
        element->name = ReadName();
        if (element->name.empty()) return Error("expected an element name after '<'");
        bool self_closing = false;
        while (true) {
          SkipSpace();
          if (pos_ >= text_.size()) return Error("unterminated tag <" + element->name + ">");
          if (StartsWith("/>")) {
            Advance(pos_ + 2);
            self_closing = true;
            break;
          }
          if (text_[pos_] == '>') {
            Advance(pos_ + 1);
            break;
          }
          const std::string attr = ReadName();
          if (attr.empty()) {
            return Error("<" + element->name + ">: unexpected character '" +
                         std::string(1, text_[pos_]) + "' (expected an attribute name)");
          }
          SkipSpace();
          if (pos_ >= text_.size() || text_[pos_] != '=') {
            return Error("<" + element->name + ">: attribute " + attr + ": expected '='");
          }
          Advance(pos_ + 1);
          SkipSpace();
          if (pos_ >= text_.size() || (text_[pos_] != '"' && text_[pos_] != '\'')) {
            return Error("<" + element->name + ">: attribute " + attr +
                         ": expected a quoted value");
          }
          const char quote = text_[pos_];
          const size_t close = text_.find(quote, pos_ + 1);
          if (close == std::string::npos) {
            return Error("<" + element->name + ">: attribute " + attr + ": unterminated value");
          }
          std::string value = Unescape(text_.substr(pos_ + 1, close - pos_ - 1));
          Advance(close + 1);
          if (!element->attributes.emplace(attr, std::move(value)).second) {
            return Error("<" + element->name + ">: attribute " + attr + " appears twice");
          }
        }
        XmlElement* raw = element.get();
        if (open.empty()) {
          if (root) return Error("a second top-level element <" + element->name + ">");
          root = std::move(element);
        } else {
          open.back()->children.push_back(std::move(element));
        }
        if (!self_closing) open.push_back(raw);
      }
    }
    if (!open.empty()) {
      return Error("element <" + open.back()->name + "> opened on line " +
                   std::to_string(open.back()->line) + " is never closed");
    }
    if (!root) return InvalidArgument(file_.string() + ": no XML element found");
    return root;
  }

 private:
  bool StartsWith(const char* s) const { return text_.compare(pos_, std::strlen(s), s) == 0; }
  void Advance(size_t to) {
    for (; pos_ < to && pos_ < text_.size(); ++pos_) {
      if (text_[pos_] == '\n') ++line_;
    }
  }
  void SkipSpace() {
    while (pos_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[pos_]))) {
      Advance(pos_ + 1);
    }
  }
  Status SkipPast(const char* end, const std::string& expected) {
    const size_t at = text_.find(end, pos_);
    if (at == std::string::npos) return Error("expected " + expected);
    Advance(at + std::strlen(end));
    return Status::Ok();
  }
  std::string ReadName() {
    const size_t start = pos_;
    while (pos_ < text_.size()) {
      const unsigned char c = static_cast<unsigned char>(text_[pos_]);
      if (!(std::isalnum(c) || c == '_' || c == '-' || c == '.' || c == ':')) break;
      ++pos_;
    }
    return text_.substr(start, pos_ - start);
  }
  static std::string Unescape(const std::string& s) {
    static const std::pair<const char*, char> kEntities[] = {
        {"&lt;", '<'}, {"&gt;", '>'}, {"&amp;", '&'}, {"&quot;", '"'}, {"&apos;", '\''}};
    std::string out;
    for (size_t i = 0; i < s.size(); ++i) {
      bool replaced = false;
      if (s[i] == '&') {
        for (const auto& [entity, c] : kEntities) {
          if (s.compare(i, std::strlen(entity), entity) == 0) {
            out += c;
            i += std::strlen(entity) - 1;
            replaced = true;
            break;
          }
        }
      }
      if (!replaced) out += s[i];
    }
    return out;
  }
  Status Error(const std::string& what) const {
    return InvalidArgument(file_.string() + ": line " + std::to_string(line_) + ": " + what);
  }

  const std::string& text_;
  const fs::path& file_;
  size_t pos_ = 0;
  int line_ = 1;
};

// A numeric attribute of a Qualisys element.
Result<double> QualisysNumber(const XmlElement& element, const std::string& attribute,
                              const fs::path& file, const std::string& camera) {
  const std::string where = Where(file, camera, element.name + "." + attribute);
  const auto it = element.attributes.find(attribute);
  if (it == element.attributes.end()) {
    return InvalidArgument(where + "missing (expected a number; <" + element.name + "> on line " +
                           std::to_string(element.line) + ")");
  }
  double v = 0.0;
  if (!ParseDouble(it->second, &v)) {
    return InvalidArgument(where + "'" + it->second + "' is not a finite number (line " +
                           std::to_string(element.line) + ")");
  }
  return v;
}

Result<const XmlElement*> QualisysChild(const XmlElement& camera_element, const std::string& child,
                                        const fs::path& file, const std::string& camera,
                                        const std::string& expected) {
  const XmlElement* c = camera_element.Child(child);
  if (c == nullptr) {
    return InvalidArgument(Where(file, camera, child) + "missing element <" + child +
                           "> (expected " + expected + "; <camera> on line " +
                           std::to_string(camera_element.line) + ")");
  }
  return c;
}

// The frame size of <dir>/<name>.<ext>, by cv::VideoCapture.
Result<ImageSize> VideoFrameSize(const fs::path& dir, const std::string& name) {
  for (const char* ext : {".mp4", ".avi", ".mov", ".mkv", ".MP4", ".AVI", ".MOV", ".MKV"}) {
    const fs::path video = dir / (name + ext);
    std::error_code ec;
    if (!fs::is_regular_file(video, ec)) continue;
    try {
      cv::VideoCapture capture(video.string());
      if (!capture.isOpened()) return DataLoss(video.string() + ": cannot be opened as a video");
      cv::Mat frame;
      if (!capture.read(frame) || frame.empty()) {
        return DataLoss(video.string() + ": no frame could be decoded");
      }
      return ImageSize{frame.cols, frame.rows};
    } catch (const cv::Exception& e) {
      return DataLoss(video.string() + ": " + e.what());
    }
  }
  return NotFound((dir / (name + ".mp4")).string() + ": no video for camera " + name +
                  " (looked for .mp4, .avi, .mov, .mkv)");
}

// ------------------------------------------------------------------------------------------------
// TOML subset.

struct TomlValue {
  enum class Kind { kString, kNumber, kBool, kArray };
  Kind kind = Kind::kNumber;
  std::string string;
  double number = 0.0;
  bool boolean = false;
  std::vector<TomlValue> array;
  int line = 0;
};

std::string TomlKind(const TomlValue& v) {
  switch (v.kind) {
    case TomlValue::Kind::kString:
      return "a string";
    case TomlValue::Kind::kNumber:
      return "a number";
    case TomlValue::Kind::kBool:
      return "a boolean";
    case TomlValue::Kind::kArray:
      return "an array of " + std::to_string(v.array.size());
  }
  return "a value";
}

struct TomlTable {
  std::string name;
  int line = 0;
  std::vector<std::pair<std::string, TomlValue>> entries;

  const TomlValue* Find(const std::string& key) const {
    for (const auto& [k, v] : entries) {
      if (k == key) return &v;
    }
    return nullptr;
  }
};

class TomlParser {
 public:
  TomlParser(const std::string& text, const fs::path& file) : text_(text), file_(file) {}

  // The tables in file order; keys before the first table header go to a table named "".
  Result<std::vector<TomlTable>> Parse() {
    std::vector<TomlTable> tables(1);
    std::set<std::string> seen_tables;
    while (true) {
      SkipBlankAndComments(/*newlines=*/true);
      if (pos_ >= text_.size()) break;
      if (text_[pos_] == '[') {
        if (text_.compare(pos_, 2, "[[") == 0) {
          return Error("arrays of tables ([[...]]) are not supported (expected [name])");
        }
        const int line = line_;
        ++pos_;
        SkipBlankAndComments(false);
        MOCAP_ASSIGN_OR_RETURN(std::string name, ParseKey());
        SkipBlankAndComments(false);
        if (pos_ >= text_.size() || text_[pos_] != ']') {
          return Error("table [" + name + ": expected ']'");
        }
        ++pos_;
        MOCAP_RETURN_IF_ERROR(EndOfLine());
        if (!seen_tables.insert(name).second) return Error("table [" + name + "] appears twice");
        tables.push_back(TomlTable{name, line, {}});
        continue;
      }
      MOCAP_ASSIGN_OR_RETURN(std::string key, ParseKey());
      key_ = key;
      SkipBlankAndComments(false);
      if (pos_ >= text_.size() || text_[pos_] != '=') return Error("expected '='");
      ++pos_;
      SkipBlankAndComments(false);
      MOCAP_ASSIGN_OR_RETURN(TomlValue value, ParseValue());
      MOCAP_RETURN_IF_ERROR(EndOfLine());
      TomlTable& table = tables.back();
      if (table.Find(key) != nullptr) {
        return Error(std::string("appears twice in ") +
                     (table.name.empty() ? std::string("the top level") : "[" + table.name + "]"));
      }
      key_.clear();
      table.entries.emplace_back(std::move(key), std::move(value));
    }
    return tables;
  }

 private:
  Status Error(const std::string& what) const {
    std::string where = file_.string() + ": line " + std::to_string(line_) + ": ";
    if (!key_.empty()) where += key_ + ": ";
    return InvalidArgument(where + what);
  }
  void SkipBlankAndComments(bool newlines) {
    while (pos_ < text_.size()) {
      const char c = text_[pos_];
      if (c == ' ' || c == '\t' || c == '\r') {
        ++pos_;
      } else if (c == '\n' && newlines) {
        ++pos_;
        ++line_;
      } else if (c == '#') {
        while (pos_ < text_.size() && text_[pos_] != '\n') ++pos_;
      } else {
        break;
      }
    }
  }
  Status EndOfLine() {
    SkipBlankAndComments(false);
    if (pos_ < text_.size() && text_[pos_] != '\n') {
      return Error("unexpected '" + std::string(1, text_[pos_]) +
                   "' (expected the end of the line)");
    }
    return Status::Ok();
  }
  Result<std::string> ParseKey() {
    if (pos_ < text_.size() && (text_[pos_] == '"' || text_[pos_] == '\'')) {
      MOCAP_ASSIGN_OR_RETURN(TomlValue s, ParseString());
      return s.string;
    }
    const size_t start = pos_;
    while (pos_ < text_.size()) {
      const unsigned char c = static_cast<unsigned char>(text_[pos_]);
      if (!(std::isalnum(c) || c == '_' || c == '-' || c == '.')) break;
      ++pos_;
    }
    if (pos_ == start) {
      if (pos_ >= text_.size()) return Error("expected a key, found the end of the file");
      return Error("unexpected '" + std::string(1, text_[pos_]) + "' (expected a key)");
    }
    return text_.substr(start, pos_ - start);
  }
  Result<TomlValue> ParseString() {
    TomlValue v;
    v.kind = TomlValue::Kind::kString;
    v.line = line_;
    const char quote = text_[pos_++];
    while (true) {
      if (pos_ >= text_.size() || text_[pos_] == '\n') return Error("unterminated string");
      const char c = text_[pos_++];
      if (c == quote) break;
      if (c == '\\' && quote == '"') {
        if (pos_ >= text_.size()) return Error("unterminated string");
        const char e = text_[pos_++];
        switch (e) {
          case 'n':
            v.string += '\n';
            break;
          case 't':
            v.string += '\t';
            break;
          case 'r':
            v.string += '\r';
            break;
          case '"':
          case '\\':
            v.string += e;
            break;
          default:
            return Error("unsupported escape '\\" + std::string(1, e) + "' in a string");
        }
      } else {
        v.string += c;
      }
    }
    return v;
  }
  Result<TomlValue> ParseValue() {
    if (pos_ >= text_.size() || text_[pos_] == '\n') {
      return Error("expected a value, found the end of the line");
    }
    const char c = text_[pos_];
    if (c == '"' || c == '\'') return ParseString();
    if (c == '[') {
      TomlValue v;
      v.kind = TomlValue::Kind::kArray;
      v.line = line_;
      ++pos_;
      while (true) {
        SkipBlankAndComments(true);
        if (pos_ >= text_.size())
          return Error("unterminated array opened on line " + std::to_string(v.line));
        if (text_[pos_] == ']') {
          ++pos_;
          break;
        }
        MOCAP_ASSIGN_OR_RETURN(TomlValue item, ParseValue());
        v.array.push_back(std::move(item));
        SkipBlankAndComments(true);
        if (pos_ < text_.size() && text_[pos_] == ',') {
          ++pos_;
        } else if (pos_ < text_.size() && text_[pos_] != ']') {
          return Error("unexpected '" + std::string(1, text_[pos_]) +
                       "' in the array opened on line " + std::to_string(v.line) +
                       " (expected ',' or ']')");
        }
      }
      return v;
    }
    if (c == '{') return Error("inline tables are not supported");
    const size_t start = pos_;
    while (pos_ < text_.size()) {
      const char d = text_[pos_];
      if (d == ',' || d == ']' || d == '#' || d == '\n' || d == ' ' || d == '\t' || d == '\r') {
        break;
      }
      ++pos_;
    }
    const std::string word = text_.substr(start, pos_ - start);
    TomlValue v;
    v.line = line_;
    if (word == "true" || word == "false") {
      v.kind = TomlValue::Kind::kBool;
      v.boolean = word == "true";
      return v;
    }
    std::string digits;
    for (const char d : word) {
      if (d != '_') digits += d;
    }
    if (digits == "inf" || digits == "+inf" || digits == "-inf" || digits == "nan" ||
        digits == "+nan" || digits == "-nan" || !ParseDouble(digits, &v.number)) {
      return Error("'" + word + "' is not a string, a finite number, a boolean or an array");
    }
    v.kind = TomlValue::Kind::kNumber;
    return v;
  }

  const std::string& text_;
  const fs::path& file_;
  size_t pos_ = 0;
  int line_ = 1;
  std::string key_;  // the key whose value is being parsed, for messages
};

// A numeric TOML array of `n` values (n == 0: any length).
Result<std::vector<double>> TomlNumbers(const TomlValue& v, size_t n, const std::string& where,
                                        const std::string& expected) {
  if (v.kind != TomlValue::Kind::kArray || (n != 0 && v.array.size() != n)) {
    return InvalidArgument(where + "expected " + expected + ", found " + TomlKind(v) + " (line " +
                           std::to_string(v.line) + ")");
  }
  std::vector<double> out;
  for (size_t i = 0; i < v.array.size(); ++i) {
    if (v.array[i].kind != TomlValue::Kind::kNumber) {
      return InvalidArgument(where + "element " + std::to_string(i) + " is " +
                             TomlKind(v.array[i]) + " (expected a number; line " +
                             std::to_string(v.array[i].line) + ")");
    }
    out.push_back(v.array[i].number);
  }
  return out;
}

Result<const TomlValue*> TomlRequired(const TomlTable& table, const std::string& key,
                                      const std::string& where, const std::string& expected) {
  const TomlValue* v = table.Find(key);
  if (v == nullptr) {
    return InvalidArgument(where + "missing (expected " + expected + "; table [" + table.name +
                           "] on line " + std::to_string(table.line) + ")");
  }
  return v;
}

Result<int> PositiveInteger(double v, const std::string& where) {
  if (!(v >= 1.0 && v <= 1e6 && v == std::floor(v))) {
    return InvalidArgument(where + FormatNumber(v) +
                           " (expected a positive integer number of pixels)");
  }
  return static_cast<int>(v);
}

Result<Camera> TomlCamera(const TomlTable& table, const fs::path& file) {
  Camera cam;
  cam.name = table.name;
  if (const TomlValue* name = table.Find("name")) {
    if (name->kind != TomlValue::Kind::kString || name->string.empty()) {
      return InvalidArgument(Where(file, table.name, "name") +
                             "expected a non-empty string, found " + TomlKind(*name) + " (line " +
                             std::to_string(name->line) + ")");
    }
    cam.name = name->string;
  }
  const std::string& c = cam.name;

  MOCAP_ASSIGN_OR_RETURN(const TomlValue* size,
                         TomlRequired(table, "size", Where(file, c, "size"), "[width, height]"));
  MOCAP_ASSIGN_OR_RETURN(std::vector<double> wh,
                         TomlNumbers(*size, 2, Where(file, c, "size"), "[width, height]"));
  MOCAP_ASSIGN_OR_RETURN(cam.width, PositiveInteger(wh[0], Where(file, c, "size[0] (width)")));
  MOCAP_ASSIGN_OR_RETURN(cam.height, PositiveInteger(wh[1], Where(file, c, "size[1] (height)")));

  const std::string k_expected = "[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]";
  MOCAP_ASSIGN_OR_RETURN(const TomlValue* matrix,
                         TomlRequired(table, "matrix", Where(file, c, "matrix"), k_expected));
  if (matrix->kind != TomlValue::Kind::kArray || matrix->array.size() != 3) {
    return InvalidArgument(Where(file, c, "matrix") + "expected " + k_expected + ", found " +
                           TomlKind(*matrix) + " (line " + std::to_string(matrix->line) + ")");
  }
  for (int r = 0; r < 3; ++r) {
    MOCAP_ASSIGN_OR_RETURN(
        std::vector<double> row,
        TomlNumbers(matrix->array[r], 3, Where(file, c, "matrix row " + std::to_string(r)),
                    "3 numbers"));
    for (int k = 0; k < 3; ++k) cam.K(r, k) = row[k];
  }
  if (!(std::abs(cam.K(1, 0)) <= 1e-9 && std::abs(cam.K(2, 0)) <= 1e-9 &&
        std::abs(cam.K(2, 1)) <= 1e-9 && std::abs(cam.K(2, 2) - 1.0) <= 1e-9)) {
    return InvalidArgument(Where(file, c, "matrix") +
                           "expected an upper triangular matrix with last row [0, 0, 1]");
  }

  MOCAP_ASSIGN_OR_RETURN(
      const TomlValue* dist,
      TomlRequired(table, "distortions", Where(file, c, "distortions"), "[k1, k2, p1, p2]"));
  MOCAP_ASSIGN_OR_RETURN(std::vector<double> d,
                         TomlNumbers(*dist, 0, Where(file, c, "distortions"), "[k1, k2, p1, p2]"));
  if (d.size() != 4 && d.size() != 5) {
    return InvalidArgument(Where(file, c, "distortions") +
                           "expected 4 values [k1, k2, p1, p2] (or 5 with k3), found " +
                           std::to_string(d.size()));
  }
  for (size_t i = 0; i < d.size(); ++i) cam.dist[static_cast<int>(i)] = d[i];

  MOCAP_ASSIGN_OR_RETURN(const TomlValue* rot,
                         TomlRequired(table, "rotation", Where(file, c, "rotation"),
                                      "a Rodrigues vector [rx, ry, rz]"));
  MOCAP_ASSIGN_OR_RETURN(std::vector<double> r, TomlNumbers(*rot, 3, Where(file, c, "rotation"),
                                                            "a Rodrigues vector [rx, ry, rz]"));
  const Vec3 rv(r[0], r[1], r[2]);
  const double angle = rv.norm();
  cam.R = angle > 0.0 ? Mat3(Eigen::AngleAxisd(angle, rv / angle).toRotationMatrix())
                      : Mat3::Identity();

  MOCAP_ASSIGN_OR_RETURN(
      const TomlValue* tr,
      TomlRequired(table, "translation", Where(file, c, "translation"), "[tx, ty, tz] in metres"));
  MOCAP_ASSIGN_OR_RETURN(std::vector<double> t, TomlNumbers(*tr, 3, Where(file, c, "translation"),
                                                            "[tx, ty, tz] in metres"));
  cam.T = Vec3(t[0], t[1], t[2]);

  if (const TomlValue* fisheye = table.Find("fisheye")) {
    if (fisheye->kind != TomlValue::Kind::kBool) {
      return InvalidArgument(Where(file, c, "fisheye") + "expected true or false, found " +
                             TomlKind(*fisheye));
    }
    if (fisheye->boolean) {
      return InvalidArgument(Where(file, c, "fisheye") +
                             "true is not supported (expected false: the camera model is a "
                             "pinhole with OpenCV's k1 k2 p1 p2 k3 distortion)");
    }
  }
  MOCAP_RETURN_IF_ERROR(ValidateCamera(cam, file));
  return cam;
}

// ------------------------------------------------------------------------------------------------
// Panoptic JSON.

Result<Eigen::MatrixXd> JsonMatrix(const nlohmann::json& j, int rows, int cols,
                                   const std::string& where, const std::string& expected) {
  Eigen::MatrixXd m(rows, cols);
  // Rows of cols values; a column (cols == 1) may also be a flat array of numbers. A flat array
  // for a matrix is refused: its row order would be a guess.
  if (j.is_array() && static_cast<int>(j.size()) == rows * cols && rows > 1 && cols > 1 &&
      j[0].is_number()) {
    return InvalidArgument(where + "expected " + expected + ", found a flat array of " +
                           std::to_string(rows * cols) + " numbers");
  }
  if (!j.is_array() || static_cast<int>(j.size()) != rows) {
    return InvalidArgument(where + "expected " + expected + ", found " + j.dump());
  }
  for (int r = 0; r < rows; ++r) {
    const nlohmann::json& row = j[static_cast<size_t>(r)];
    if (cols == 1 && row.is_number()) {
      m(r, 0) = row.get<double>();
      continue;
    }
    if (!row.is_array() || static_cast<int>(row.size()) != cols) {
      return InvalidArgument(where + "row " + std::to_string(r) + ": expected " +
                             std::to_string(cols) + " numbers, found " + row.dump());
    }
    for (int k = 0; k < cols; ++k) {
      const nlohmann::json& v = row[static_cast<size_t>(k)];
      if (!v.is_number() || !std::isfinite(v.get<double>())) {
        return InvalidArgument(where + "element (" + std::to_string(r) + ", " + std::to_string(k) +
                               ") is " + v.dump() + " (expected a finite number)");
      }
      m(r, k) = v.get<double>();
    }
  }
  if (!m.array().isFinite().all()) return InvalidArgument(where + "expected finite numbers");
  return m;
}

Result<Camera> PanopticCamera(const nlohmann::json& j, size_t index, const fs::path& file,
                              const PanopticReadOptions& options) {
  std::string c = "#" + std::to_string(index);
  if (!j.is_object()) {
    return InvalidArgument(Where(file, c, "") + "expected an object, found " + j.dump());
  }
  Camera cam;
  const auto name = j.find("name");
  if (name == j.end() || !name->is_string() || name->get<std::string>().empty()) {
    return InvalidArgument(Where(file, c, "name") + "expected a non-empty string");
  }
  cam.name = name->get<std::string>();
  c = cam.name;
  auto field = [&](const char* key, const std::string& expected) -> Result<const nlohmann::json*> {
    const auto it = j.find(key);
    if (it == j.end()) {
      return InvalidArgument(Where(file, c, key) + "missing (expected " + expected + ")");
    }
    return &*it;
  };
  MOCAP_ASSIGN_OR_RETURN(const nlohmann::json* res, field("resolution", "[width, height]"));
  if (!res->is_array() || res->size() != 2 || !(*res)[0].is_number_integer() ||
      !(*res)[1].is_number_integer() || (*res)[0].get<int64_t>() <= 0 ||
      (*res)[1].get<int64_t>() <= 0 || (*res)[0].get<int64_t>() > 1000000 ||
      (*res)[1].get<int64_t>() > 1000000) {
    return InvalidArgument(Where(file, c, "resolution") +
                           "expected [width, height], positive integers, found " + res->dump());
  }
  cam.width = static_cast<int>((*res)[0].get<int64_t>());
  cam.height = static_cast<int>((*res)[1].get<int64_t>());

  MOCAP_ASSIGN_OR_RETURN(const nlohmann::json* k, field("K", "a 3x3 matrix"));
  MOCAP_ASSIGN_OR_RETURN(const Eigen::MatrixXd km,
                         JsonMatrix(*k, 3, 3, Where(file, c, "K"), "a 3x3 matrix (3 rows of 3)"));
  cam.K = km;

  MOCAP_ASSIGN_OR_RETURN(const nlohmann::json* dist, field("distCoef", "5 numbers"));
  if (!dist->is_array() || dist->size() != 5) {
    return InvalidArgument(Where(file, c, "distCoef") +
                           "expected 5 numbers (k1 k2 p1 p2 k3), found " + dist->dump());
  }
  for (size_t i = 0; i < dist->size(); ++i) {
    const nlohmann::json& v = (*dist)[i];
    if (!v.is_number() || !std::isfinite(v.get<double>())) {
      return InvalidArgument(Where(file, c, "distCoef") + "element " + std::to_string(i) + " is " +
                             v.dump() + " (expected a finite number)");
    }
    cam.dist[static_cast<int>(i)] = v.get<double>();
  }

  MOCAP_ASSIGN_OR_RETURN(const nlohmann::json* r, field("R", "a 3x3 rotation"));
  MOCAP_ASSIGN_OR_RETURN(const Eigen::MatrixXd rm,
                         JsonMatrix(*r, 3, 3, Where(file, c, "R"), "a 3x3 rotation (3 rows of 3)"));
  MOCAP_ASSIGN_OR_RETURN(cam.R, SnapRotation(rm, options.rotation_tolerance, Where(file, c, "R")));

  MOCAP_ASSIGN_OR_RETURN(const nlohmann::json* t, field("t", "[[tx], [ty], [tz]] in centimetres"));
  MOCAP_ASSIGN_OR_RETURN(const Eigen::MatrixXd tm,
                         JsonMatrix(*t, 3, 1, Where(file, c, "t"), "[[tx], [ty], [tz]] (cm)"));
  cam.T = tm.col(0) / 100.0;
  MOCAP_RETURN_IF_ERROR(ValidateCamera(cam, file));
  return cam;
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  if (s.size() < suffix.size()) return false;
  for (size_t i = 0; i < suffix.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(s[s.size() - suffix.size() + i])) !=
        std::tolower(static_cast<unsigned char>(suffix[i]))) {
      return false;
    }
  }
  return true;
}

}  // namespace

Status QualisysReadOptions::Validate() const {
  if (!(distortion_divisor > 0.0) || !std::isfinite(distortion_divisor)) {
    return InvalidArgument(
        "QualisysReadOptions.distortion_divisor: " + FormatNumber(distortion_divisor) +
        " (expected a positive finite number)");
  }
  return CheckTolerance(rotation_tolerance, "QualisysReadOptions");
}

Status PanopticReadOptions::Validate() const {
  return CheckTolerance(rotation_tolerance, "PanopticReadOptions");
}

Result<std::vector<Camera>> ReadQualisysCalibration(const fs::path& path,
                                                    const QualisysReadOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_ASSIGN_OR_RETURN(const std::string text, ReadText(path));
  XmlParser parser(text, path);
  MOCAP_ASSIGN_OR_RETURN(const std::unique_ptr<XmlElement> root, parser.Parse());
  if (root->name != "calibration") {
    return InvalidArgument(path.string() + ": top-level element is <" + root->name +
                           "> (expected <calibration>)");
  }
  const XmlElement* cameras = root->Child("cameras");
  if (cameras == nullptr) {
    return InvalidArgument(path.string() + ": missing <cameras> in <calibration>");
  }
  std::vector<Camera> out;
  std::set<std::string> names;
  int index = 0;
  for (const auto& element : cameras->children) {
    if (element->name != "camera") continue;
    ++index;
    const auto serial = element->attributes.find("serial");
    if (serial == element->attributes.end() || serial->second.empty()) {
      return InvalidArgument(Where(path, "#" + std::to_string(index), "camera.serial") +
                             "missing (expected the camera name; line " +
                             std::to_string(element->line) + ")");
    }
    Camera cam;
    cam.name = serial->second;
    const std::string& c = cam.name;
    if (!names.insert(c).second) {
      return InvalidArgument(Where(path, c, "camera.serial") + "appears twice");
    }
    if (element->attributes.count("viewrotation") != 0) {
      MOCAP_ASSIGN_OR_RETURN(const double rotation,
                             QualisysNumber(*element, "viewrotation", path, c));
      if (rotation != 0.0) {
        return InvalidArgument(Where(path, c, "camera.viewrotation") + FormatNumber(rotation) +
                               " is not supported (expected 0: images stored as calibrated)");
      }
    }

    MOCAP_ASSIGN_OR_RETURN(
        const XmlElement* fov,
        QualisysChild(*element, "fov_video", path, c, "the video window left, top, right, bottom"));
    MOCAP_ASSIGN_OR_RETURN(const double left, QualisysNumber(*fov, "left", path, c));
    MOCAP_ASSIGN_OR_RETURN(const double top, QualisysNumber(*fov, "top", path, c));
    MOCAP_ASSIGN_OR_RETURN(const double right, QualisysNumber(*fov, "right", path, c));
    MOCAP_ASSIGN_OR_RETURN(const double bottom, QualisysNumber(*fov, "bottom", path, c));
    MOCAP_ASSIGN_OR_RETURN(
        cam.width,
        PositiveInteger(right - left + 1.0, Where(path, c, "fov_video right - left + 1")));
    MOCAP_ASSIGN_OR_RETURN(
        cam.height,
        PositiveInteger(bottom - top + 1.0, Where(path, c, "fov_video bottom - top + 1")));

    MOCAP_ASSIGN_OR_RETURN(const XmlElement* intrinsic,
                           QualisysChild(*element, "intrinsic", path, c,
                                         "focal lengths, centre point and distortion"));
    constexpr double kSubPixel = 64.0;  // Qualisys sensor coordinates are in 1/64 pixel
    MOCAP_ASSIGN_OR_RETURN(const double fu, QualisysNumber(*intrinsic, "focalLengthU", path, c));
    MOCAP_ASSIGN_OR_RETURN(const double fv, QualisysNumber(*intrinsic, "focalLengthV", path, c));
    MOCAP_ASSIGN_OR_RETURN(const double cu, QualisysNumber(*intrinsic, "centerPointU", path, c));
    MOCAP_ASSIGN_OR_RETURN(const double cv, QualisysNumber(*intrinsic, "centerPointV", path, c));
    double skew = 0.0;
    if (intrinsic->attributes.count("skew") != 0) {
      MOCAP_ASSIGN_OR_RETURN(skew, QualisysNumber(*intrinsic, "skew", path, c));
    }
    cam.K << fu / kSubPixel, skew / kSubPixel, cu / kSubPixel - left,  //
        0.0, fv / kSubPixel, cv / kSubPixel - top,                     //
        0.0, 0.0, 1.0;
    static const char* const kDistortion[5] = {"radialDistortion1", "radialDistortion2",
                                               "tangentalDistortion1", "tangentalDistortion2",
                                               "radialDistortion3"};
    for (int i = 0; i < 5; ++i) {
      MOCAP_ASSIGN_OR_RETURN(const double d, QualisysNumber(*intrinsic, kDistortion[i], path, c));
      cam.dist[i] = d / options.distortion_divisor;
    }

    MOCAP_ASSIGN_OR_RETURN(const XmlElement* transform,
                           QualisysChild(*element, "transform", path, c,
                                         "the camera position x y z (mm) and rotation r11..r33"));
    Vec3 position;
    MOCAP_ASSIGN_OR_RETURN(position.x(), QualisysNumber(*transform, "x", path, c));
    MOCAP_ASSIGN_OR_RETURN(position.y(), QualisysNumber(*transform, "y", path, c));
    MOCAP_ASSIGN_OR_RETURN(position.z(), QualisysNumber(*transform, "z", path, c));
    Mat3 m;
    for (int r = 0; r < 3; ++r) {
      for (int k = 0; k < 3; ++k) {
        const std::string attr = "r" + std::to_string(r + 1) + std::to_string(k + 1);
        MOCAP_ASSIGN_OR_RETURN(m(r, k), QualisysNumber(*transform, attr, path, c));
      }
    }
    MOCAP_ASSIGN_OR_RETURN(const Mat3 rows, SnapRotation(m, options.rotation_tolerance,
                                                         Where(path, c, "transform r11..r33")));
    // Qualisys cameras look along -Z with image up along +Y; OpenCV's along +Z with +Y down.
    cam.R = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal() * rows;
    cam.T = -cam.R * (position / 1000.0);

    if (!options.video_dir.empty()) {
      MOCAP_ASSIGN_OR_RETURN(const ImageSize frame, VideoFrameSize(options.video_dir, c));
      constexpr int kMaxCrop = 16;  // pixels: the padding of a video coder's macroblocks
      if (frame.width > cam.width || frame.height > cam.height ||
          frame.width < cam.width - kMaxCrop || frame.height < cam.height - kMaxCrop) {
        return InvalidArgument(Where(path, c, "fov_video") + "the calibrated window is " +
                               std::to_string(cam.width) + "x" + std::to_string(cam.height) +
                               " but the video in " + options.video_dir.string() + " is " +
                               std::to_string(frame.width) + "x" + std::to_string(frame.height) +
                               " (expected the window, or the window cropped by at most " +
                               std::to_string(kMaxCrop) + " pixels at the right and bottom)");
      }
      cam.width = frame.width;
      cam.height = frame.height;
    }
    MOCAP_RETURN_IF_ERROR(ValidateCamera(cam, path));
    out.push_back(std::move(cam));
  }
  if (out.empty()) {
    return InvalidArgument(path.string() + ": no <camera> in <cameras> (expected at least one)");
  }
  return out;
}

Result<std::vector<Camera>> ReadTomlCalibration(const fs::path& path) {
  MOCAP_ASSIGN_OR_RETURN(const std::string text, ReadText(path));
  TomlParser parser(text, path);
  MOCAP_ASSIGN_OR_RETURN(const std::vector<TomlTable> tables, parser.Parse());
  std::vector<Camera> out;
  std::set<std::string> names;
  for (const TomlTable& table : tables) {
    if (table.name.empty()) {
      if (!table.entries.empty()) {
        return InvalidArgument(path.string() + ": key " + table.entries.front().first + " (line " +
                               std::to_string(table.entries.front().second.line) +
                               ") is outside any [camera] table");
      }
      continue;
    }
    if (table.name == "metadata") continue;
    MOCAP_ASSIGN_OR_RETURN(Camera cam, TomlCamera(table, path));
    if (!names.insert(cam.name).second) {
      return InvalidArgument(Where(path, cam.name, "name") + "appears twice (table [" + table.name +
                             "])");
    }
    out.push_back(std::move(cam));
  }
  if (out.empty()) {
    return InvalidArgument(path.string() + ": no camera table (expected [cam_01] or similar)");
  }
  return out;
}

Result<std::string> CamerasToToml(const std::vector<Camera>& cameras, bool keep_k3) {
  std::ostringstream s;
  auto triple = [](double a, double b, double c) {
    return "[" + Exact(a) + ", " + Exact(b) + ", " + Exact(c) + "]";
  };
  std::set<std::string> names;
  for (size_t i = 0; i < cameras.size(); ++i) {
    const Camera& cam = cameras[i];
    const Status valid = cam.Validate();
    if (!valid.ok()) return valid;
    if (!names.insert(cam.name).second) {
      return InvalidArgument("camera " + cam.name + ": name appears twice");
    }
    if (!keep_k3 && cam.dist[4] != 0.0) {
      return InvalidArgument("camera " + cam.name + ": dist: k3 = " + FormatNumber(cam.dist[4]) +
                             " (expected 0: Pose2Sim files carry k1 k2 p1 p2; pass keep_k3)");
    }
    char table[32];
    std::snprintf(table, sizeof(table), "cam_%02zu", i + 1);
    std::string name;
    for (const char ch : cam.name) {
      if (ch == '"' || ch == '\\') name += '\\';
      if (ch == '\n') {
        name += "\\n";
        continue;
      }
      name += ch;
    }
    const Eigen::AngleAxisd aa(cam.R);
    const Vec3 rv = aa.axis() * aa.angle();
    s << "[" << table << "]\n";
    s << "name = \"" << name << "\"\n";
    s << "size = [" << cam.width << ", " << cam.height << "]\n";
    s << "matrix = [" << triple(cam.K(0, 0), cam.K(0, 1), cam.K(0, 2)) << ", "
      << triple(cam.K(1, 0), cam.K(1, 1), cam.K(1, 2)) << ", "
      << triple(cam.K(2, 0), cam.K(2, 1), cam.K(2, 2)) << "]\n";
    s << "distortions = [" << Exact(cam.dist[0]) << ", " << Exact(cam.dist[1]) << ", "
      << Exact(cam.dist[2]) << ", " << Exact(cam.dist[3]);
    if (keep_k3) s << ", " << Exact(cam.dist[4]);
    s << "]\n";
    s << "rotation = " << triple(rv.x(), rv.y(), rv.z()) << "\n";
    s << "translation = " << triple(cam.T.x(), cam.T.y(), cam.T.z()) << "\n";
    s << "fisheye = false\n\n";
  }
  s << "[metadata]\nadjusted = false\nerror = 0.0\n";
  return s.str();
}

Result<std::vector<Camera>> ReadPanopticCalibration(const fs::path& path,
                                                    const PanopticReadOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_ASSIGN_OR_RETURN(const std::string text, ReadText(path));
  nlohmann::json root;
  try {
    root = nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    return InvalidArgument(path.string() + ": not valid JSON (" + e.what() + ")");
  }
  if (!root.is_object() || !root.contains("cameras") || !root["cameras"].is_array()) {
    return InvalidArgument(path.string() +
                           ": cameras: missing (expected an object with a "
                           "\"cameras\" array)");
  }
  std::vector<Camera> out;
  std::set<std::string> names;
  const nlohmann::json& cameras = root["cameras"];
  for (size_t i = 0; i < cameras.size(); ++i) {
    const nlohmann::json& j = cameras[i];
    if (!options.camera_type.empty()) {
      const auto type = j.is_object() ? j.find("type") : j.end();
      if (j.is_object() && (type == j.end() || !type->is_string())) {
        const std::string c = j.contains("name") && j["name"].is_string()
                                  ? j["name"].get<std::string>()
                                  : "#" + std::to_string(i);
        return InvalidArgument(Where(path, c, "type") +
                               "missing (expected a string to compare with the camera type '" +
                               options.camera_type + "')");
      }
      if (j.is_object() && type->get<std::string>() != options.camera_type) continue;
    }
    MOCAP_ASSIGN_OR_RETURN(Camera cam, PanopticCamera(j, i, path, options));
    if (!names.insert(cam.name).second) {
      return InvalidArgument(Where(path, cam.name, "name") + "appears twice");
    }
    out.push_back(std::move(cam));
  }
  if (out.empty()) {
    return InvalidArgument(
        path.string() + ": cameras: no camera" +
        (options.camera_type.empty() ? std::string("") : " of type '" + options.camera_type + "'") +
        " (expected at least one)");
  }
  return out;
}

Result<std::vector<Camera>> ImportCalibration(const fs::path& path) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) {
    if (fs::is_regular_file(path / "intri.yml", ec) &&
        fs::is_regular_file(path / "extri.yml", ec)) {
      return ReadCaptureCalibration(path);
    }
    return InvalidArgument(path.string() +
                           ": a folder without intri.yml and extri.yml (expected an EasyMocap "
                           "calibration folder, or a .qca.txt, .toml or .json file)");
  }
  const std::string name = path.filename().string();
  if (EndsWith(name, ".qca.txt") || EndsWith(name, ".qca")) return ReadQualisysCalibration(path);
  if (EndsWith(name, ".toml")) return ReadTomlCalibration(path);
  if (EndsWith(name, ".json")) return ReadPanopticCalibration(path);
  MOCAP_ASSIGN_OR_RETURN(const std::string text, ReadText(path));
  if (text.find("<calibration") != std::string::npos) return ReadQualisysCalibration(path);
  size_t start = text.find_first_not_of(" \t\r\n");
  if (start != std::string::npos && text[start] == '{') return ReadPanopticCalibration(path);
  std::istringstream lines(text);
  for (std::string line; std::getline(lines, line);) {
    const size_t first = line.find_first_not_of(" \t");
    if (first == std::string::npos || line[first] == '#') continue;
    if (line[first] == '[') return ReadTomlCalibration(path);
    break;
  }
  return InvalidArgument(path.string() +
                         ": unknown calibration format (expected a .qca.txt, .toml or .json file, "
                         "or a folder with intri.yml and extri.yml)");
}

}  // namespace mocap
