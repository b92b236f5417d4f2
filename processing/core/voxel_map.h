// A hash map from voxel keys (processing/core/voxel_key.h), or any 64-bit keys
// but all ones, to values, for maps that are looked up far more often than
// changed: open addressing with linear probing, at most half full, the
// values packed in one array. A lookup reads one slot's cache line and then
// the value, where std::unordered_map divides by a prime and follows a node
// chain.
#pragma once

#include <bit>
#include <cstddef>
#include <cstdint>
#include <span>
#include <utility>
#include <vector>

namespace hazmap {

template <typename V>
class VoxelMap {
 public:
  size_t size() const { return values_.size(); }
  bool empty() const { return values_.empty(); }
  // The values, in the order their keys were inserted, except that an erase
  // moves the last into the freed place.
  std::span<const V> values() const { return values_; }

  // The key's value, or null. Valid until the next insert or erase.
  const V* Find(uint64_t key) const {
    if (slots_.empty()) return nullptr;
    const Slot& s = slots_[Probe(key)];
    return s.key == key ? &values_[s.value] : nullptr;
  }
  V* Find(uint64_t key) { return const_cast<V*>(static_cast<const VoxelMap&>(*this).Find(key)); }

  // The key's value, inserted as V{} if absent.
  V& operator[](uint64_t key) {
    if (2 * (values_.size() + 1) > slots_.size()) Grow();
    Slot& s = slots_[Probe(key)];
    if (s.key != key) {
      s = {key, uint32_t(values_.size())};
      keys_.push_back(key);
      values_.emplace_back();
    }
    return values_[s.value];
  }

  // Removes the key if present. The last value moves into the freed place,
  // and the slots after the key's close up (backward shift: no tombstones,
  // so lookups stay as short as in a table that never had the key).
  void Erase(uint64_t key) {
    if (slots_.empty()) return;
    size_t hole = Probe(key);
    if (slots_[hole].key != key) return;
    const uint32_t freed = slots_[hole].value;
    if (freed + 1 != values_.size()) {
      values_[freed] = std::move(values_.back());
      keys_[freed] = keys_.back();
      slots_[Probe(keys_[freed])].value = freed;
    }
    values_.pop_back(), keys_.pop_back();
    const size_t mask = slots_.size() - 1;
    for (size_t i = (hole + 1) & mask; slots_[i].key != kEmpty; i = (i + 1) & mask) {
      // A slot may move back into the hole when its home is not in (hole, i].
      const size_t home = Home(slots_[i].key);
      if (((i - home) & mask) >= ((i - hole) & mask)) {
        slots_[hole] = slots_[i];
        hole = i;
      }
    }
    slots_[hole].key = kEmpty;
  }

 private:
  static constexpr uint64_t kEmpty = ~uint64_t{0};  // no packed key is all ones
  struct Slot {
    uint64_t key = kEmpty;
    uint32_t value = 0;  // its place in values_
  };

  size_t Home(uint64_t key) const { return size_t((key * 0x9E3779B97F4A7C15ull) >> shift_); }
  // The key's slot, or the empty one where it would go.
  size_t Probe(uint64_t key) const {
    const size_t mask = slots_.size() - 1;
    size_t i = Home(key);
    while (slots_[i].key != key && slots_[i].key != kEmpty) i = (i + 1) & mask;
    return i;
  }
  void Grow() {
    const size_t capacity = slots_.empty() ? 64 : 2 * slots_.size();
    slots_.assign(capacity, Slot{});
    shift_ = 64 - std::countr_zero(capacity);
    for (uint32_t v = 0; v < keys_.size(); ++v) slots_[Probe(keys_[v])] = {keys_[v], v};
  }

  std::vector<Slot> slots_;
  std::vector<uint64_t> keys_;  // of values_, place by place
  std::vector<V> values_;
  int shift_ = 64;
};

}  // namespace hazmap
