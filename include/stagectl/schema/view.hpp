#pragma once
// A view of a described struct (stagectl/schema/field.hpp) that keeps some of its keys: the
// same visit_fields, the same Fields, with the keys a test leaves out skipped. A machine file
// (stagectl/config/machine_schema.hpp) is read through views of the single-axis file's
// sections, so that a key is still described once.
//
// A test is any class with
//   bool leaf(std::string_view path) const;   // keep this number, word, list, ...
//   Keep section(std::string_view path) const;  // keep this section whole, in part, or not
// where path is the key path relative to the viewed struct ("learning.thread").

#include <string>
#include <string_view>
#include <utility>

#include "stagectl/schema/field.hpp"

namespace stagectl::schema {

enum class Keep : std::uint8_t { kNone, kSome, kAll };

// The struct s seen through test; prefix is the path of s within the viewed whole.
template <class S, class Test>
struct View {
  S& s;
  const Test& test;
  std::string prefix;
};

// Forwards the fields the test keeps to the archive A.
template <class A, class Test>
class ViewArchive {
 public:
  ViewArchive(A& archive, const Test& test, std::string prefix)
      : a_(archive), test_(test), prefix_(std::move(prefix)) {}

  template <class... R>
  void number(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.number(f, std::forward<R>(r)...);
  }
  template <class... R>
  void optional_number(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.optional_number(f, std::forward<R>(r)...);
  }
  template <class... R>
  void integer(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.integer(f, std::forward<R>(r)...);
  }
  template <class... R>
  void seed(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.seed(f, std::forward<R>(r)...);
  }
  template <class... R>
  void boolean(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.boolean(f, std::forward<R>(r)...);
  }
  template <class... R>
  void text(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.text(f, std::forward<R>(r)...);
  }
  template <class... R>
  void choice(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.choice(f, std::forward<R>(r)...);
  }
  template <class... R>
  void list(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.list(f, std::forward<R>(r)...);
  }
  template <class... R>
  void numbers(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.numbers(f, std::forward<R>(r)...);
  }
  template <class... R>
  void per_basis(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.per_basis(f, std::forward<R>(r)...);
  }
  template <class... R>
  void custom(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.custom(f, std::forward<R>(r)...);
  }
  template <class... R>
  void optional_section(const Field& f, R&&... r) {
    if (test_.leaf(path(f))) a_.optional_section(f, std::forward<R>(r)...);
  }
  template <class S>
  void section(const Field& f, S& s) {
    const std::string p = path(f);
    switch (test_.section(p)) {
      case Keep::kAll:
        a_.section(f, s);
        break;
      case Keep::kSome: {
        View<S, Test> part{s, test_, p};
        a_.section(f, part);
        break;
      }
      case Keep::kNone:
        break;
    }
  }

 private:
  std::string path(const Field& f) const {
    return prefix_.empty() ? std::string(f.key) : prefix_ + "." + std::string(f.key);
  }
  A& a_;
  const Test& test_;
  std::string prefix_;
};

template <class A, class S, class Test>
void visit_fields(A& a, const View<S, Test>& v) {
  ViewArchive<A, Test> kept(a, v.test, v.prefix);
  visit_fields(kept, v.s);
}

}  // namespace stagectl::schema
