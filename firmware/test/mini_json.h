// Just enough JSON to read tests/vectors/protocol_v2.json: objects, arrays,
// strings (with simple escapes), integers, true, false, null.
#ifndef HPS_TEST_MINI_JSON_H
#define HPS_TEST_MINI_JSON_H

#include <cstdint>
#include <cstdlib>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace json {

struct Value {
  enum Kind { kNull, kBool, kNumber, kString, kArray, kObject } kind = kNull;
  bool boolean = false;
  long long number = 0;
  std::string text;
  std::vector<Value> items;
  std::map<std::string, Value> fields;

  const Value& operator[](const std::string& key) const {
    auto it = fields.find(key);
    if (it == fields.end()) throw std::runtime_error("missing key " + key);
    return it->second;
  }
  const Value& operator[](size_t i) const { return items.at(i); }
  bool has(const std::string& key) const { return fields.count(key) != 0; }
  bool is_null() const { return kind == kNull; }
  long long i() const { return number; }
  const std::string& s() const { return text; }
  size_t size() const { return kind == kArray ? items.size() : fields.size(); }
};

class Parser {
 public:
  explicit Parser(const std::string& t) : t_(t) {}
  Value parse() {
    Value v = value();
    space();
    if (p_ != t_.size()) fail("trailing characters");
    return v;
  }

 private:
  [[noreturn]] void fail(const char* what) {
    throw std::runtime_error(std::string("json: ") + what + " at " + std::to_string(p_));
  }
  void space() {
    while (p_ < t_.size() && (t_[p_] == ' ' || t_[p_] == '\n' || t_[p_] == '\r' || t_[p_] == '\t')) p_++;
  }
  bool eat(char c) {
    space();
    if (p_ < t_.size() && t_[p_] == c) {
      p_++;
      return true;
    }
    return false;
  }
  std::string string() {
    if (!eat('"')) fail("expected a string");
    std::string out;
    while (p_ < t_.size() && t_[p_] != '"') {
      char c = t_[p_++];
      if (c == '\\') {
        char e = t_[p_++];
        out += e == 'n' ? '\n' : e == 't' ? '\t' : e;
      } else {
        out += c;
      }
    }
    p_++;
    return out;
  }
  Value value() {
    space();
    Value v;
    if (p_ >= t_.size()) fail("unexpected end");
    char c = t_[p_];
    if (c == '{') {
      p_++;
      v.kind = Value::kObject;
      if (eat('}')) return v;
      do {
        std::string key = string();
        if (!eat(':')) fail("expected ':'");
        v.fields[key] = value();
      } while (eat(','));
      if (!eat('}')) fail("expected '}'");
    } else if (c == '[') {
      p_++;
      v.kind = Value::kArray;
      if (eat(']')) return v;
      do v.items.push_back(value());
      while (eat(','));
      if (!eat(']')) fail("expected ']'");
    } else if (c == '"') {
      v.kind = Value::kString;
      v.text = string();
    } else if (t_.compare(p_, 4, "true") == 0) {
      v.kind = Value::kBool;
      v.boolean = true;
      p_ += 4;
    } else if (t_.compare(p_, 5, "false") == 0) {
      v.kind = Value::kBool;
      p_ += 5;
    } else if (t_.compare(p_, 4, "null") == 0) {
      p_ += 4;
    } else {
      char* end = nullptr;
      v.kind = Value::kNumber;
      v.number = std::strtoll(t_.c_str() + p_, &end, 10);
      if (end == t_.c_str() + p_) fail("bad value");
      p_ = static_cast<size_t>(end - t_.c_str());
    }
    return v;
  }
  const std::string& t_;
  size_t p_ = 0;
};

inline std::vector<uint8_t> hex(const std::string& h) {
  std::vector<uint8_t> out;
  for (size_t i = 0; i + 1 < h.size(); i += 2) out.push_back(static_cast<uint8_t>(std::stoi(h.substr(i, 2), nullptr, 16)));
  return out;
}

inline std::string to_hex(const uint8_t* d, size_t n) {
  static const char* k = "0123456789abcdef";
  std::string s;
  for (size_t i = 0; i < n; i++) {
    s += k[d[i] >> 4];
    s += k[d[i] & 15];
  }
  return s;
}

}  // namespace json

#endif
