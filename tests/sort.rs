//! The GPU radix sort (src/render/sort.rs) against a CPU stable sort, on lavapipe with the
//! validation layer: random, sorted, reversed and constant keys, odd lengths, short keys,
//! stability, the local scope, errors, and the throughput of 1M keys in both scopes.

mod common;

use strahl::error::Error;
use strahl::render::sort::{RadixSort, SortScope};

/// A reproducible xorshift64* stream (Vigna 2016): no dependency, same data on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 32) as u32
    }
}

fn mask(key_bits: u32) -> u32 {
    if key_bits >= 32 { u32::MAX } else { (1u32 << key_bits) - 1 }
}

/// The CPU answer: a stable sort of the pairs by the low `key_bits` bits of the key.
fn cpu_sort(keys: &[u32], values: &[u32], key_bits: u32) -> (Vec<u32>, Vec<u32>) {
    let mut pairs: Vec<(u32, u32)> = keys.iter().copied().zip(values.iter().copied()).collect();
    pairs.sort_by_key(|&(k, _)| k & mask(key_bits)); // sort_by_key is stable
    pairs.into_iter().unzip()
}

fn check_global(sort: &mut RadixSort, keys: &[u32], key_bits: u32, what: &str) {
    // values = original index, so equal keys must come out with increasing values.
    let values: Vec<u32> = (0..keys.len() as u32).collect();
    let (k, v) = sort.sort(keys, &values, key_bits, SortScope::Global).unwrap();
    let (ek, ev) = cpu_sort(keys, &values, key_bits);
    assert!(k == ek, "{what}: keys differ from the CPU sort (n = {}, key_bits = {key_bits})", keys.len());
    assert!(v == ev, "{what}: values differ from the CPU stable sort (n = {}, key_bits = {key_bits})", keys.len());
}

#[test]
fn global_sort_matches_cpu_stable_sort() {
    let ctx = common::context();
    {
        let mut sort = RadixSort::new(&ctx, 300_000).unwrap();
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for n in [1usize, 2, 3, 255, 257, 1000, 1023, 1024, 1025, 2047, 2049, 65_537, 300_000] {
            let keys: Vec<u32> = (0..n).map(|_| rng.next()).collect();
            check_global(&mut sort, &keys, 32, "random");
        }
        let n = 200_003;
        let random: Vec<u32> = (0..n).map(|_| rng.next()).collect();
        let mut sorted = random.clone();
        sorted.sort();
        check_global(&mut sort, &sorted, 32, "already sorted");
        let reversed: Vec<u32> = sorted.iter().rev().copied().collect();
        check_global(&mut sort, &reversed, 32, "reversed");
        check_global(&mut sort, &vec![0xdead_beef; n], 32, "all equal");
        check_global(&mut sort, &vec![0; 4099], 32, "all zero");
        check_global(&mut sort, &vec![u32::MAX; 4099], 32, "all ones");
        // Few distinct keys: long runs of equal keys, where stability shows.
        let few: Vec<u32> = (0..n).map(|_| rng.next() % 5 * 0x0101_0101).collect();
        check_global(&mut sort, &few, 32, "five distinct keys");
        common::assert_validation_clean(&ctx);
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn more_blocks_than_one_scan_round() {
    // Over 1024 blocks, so the per-digit scan (4 counts per invocation, up to 256 invocations)
    // needs several rounds and carries between them; short keys keep it quick on lavapipe.
    let ctx = common::context();
    {
        let block = RadixSort::new(&ctx, 0).unwrap().block_size() as usize;
        let n = 1025 * block + block / 3;
        let mut sort = RadixSort::new(&ctx, n as u32).unwrap();
        let mut rng = Rng(4242);
        for key_bits in [8u32, 16] {
            let keys: Vec<u32> = (0..n).map(|_| rng.next() & mask(key_bits)).collect();
            check_global(&mut sort, &keys, key_bits, "large");
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn short_keys_sort_only_their_bits() {
    let ctx = common::context();
    {
        let mut sort = RadixSort::new(&ctx, 100_000).unwrap();
        let mut rng = Rng(12345);
        for key_bits in [1u32, 4, 8, 12, 16, 20, 24, 31] {
            // Masked keys, as a caller with short keys has them.
            let keys: Vec<u32> = (0..77_777).map(|_| rng.next() & mask(key_bits)).collect();
            check_global(&mut sort, &keys, key_bits, "masked keys");
            // Unmasked keys: the order is by the low bits only, and stable in them.
            let keys: Vec<u32> = (0..5_001).map(|_| rng.next()).collect();
            check_global(&mut sort, &keys, key_bits, "unmasked keys");
        }
        assert_eq!(RadixSort::passes(12), 2);
        assert_eq!(RadixSort::passes(32), 4);
        // key_bits = 0: nothing to sort by, the pairs stay as they are.
        let keys: Vec<u32> = (0..1000).map(|_| rng.next()).collect();
        let values: Vec<u32> = (0..1000).collect();
        let (k, v) = sort.sort(&keys, &values, 0, SortScope::Global).unwrap();
        assert_eq!((k, v), (keys, values));
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn local_sort_sorts_each_block() {
    let ctx = common::context();
    {
        let mut sort = RadixSort::new(&ctx, 100_000).unwrap();
        let block = sort.block_size() as usize;
        let mut rng = Rng(777);
        for (n, key_bits) in [(1usize, 32u32), (3, 32), (257, 32), (block, 32), (block + 1, 32), (99_999, 32), (50_000, 12), (10_000, 3)] {
            let keys: Vec<u32> = (0..n).map(|_| rng.next() & mask(key_bits)).collect();
            let values: Vec<u32> = (0..n as u32).collect();
            let (k, v) = sort.sort(&keys, &values, key_bits, SortScope::Local).unwrap();
            // Each block equals the CPU's stable sort of that block: sorted, stable, same set.
            let mut expected_keys = Vec::with_capacity(n);
            let mut expected_values = Vec::with_capacity(n);
            for start in (0..n).step_by(block) {
                let end = (start + block).min(n);
                let (bk, bv) = cpu_sort(&keys[start..end], &values[start..end], key_bits);
                expected_keys.extend(bk);
                expected_values.extend(bv);
            }
            assert!(k == expected_keys, "local sort keys differ (n = {n}, key_bits = {key_bits})");
            assert!(v == expected_values, "local sort values differ (n = {n}, key_bits = {key_bits})");
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn errors_are_reported_not_panicked() {
    let ctx = common::context();
    {
        let mut sort = RadixSort::new(&ctx, 1000).unwrap();
        let keys = vec![1u32; 1001];
        assert!(matches!(sort.sort(&keys, &keys, 32, SortScope::Global), Err(Error::Invalid(_))));
        assert!(matches!(sort.sort(&keys[..10], &keys[..9], 32, SortScope::Global), Err(Error::Invalid(_))));
        assert!(matches!(sort.sort(&keys[..10], &keys[..10], 33, SortScope::Local), Err(Error::Invalid(_))));
        assert!(matches!(sort.throughput(1001, 32, SortScope::Global, 1), Err(Error::Invalid(_))));
        assert_eq!(sort.sort(&[], &[], 32, SortScope::Global).unwrap(), (vec![], vec![]));
        // The sort still works after refusals.
        check_global(&mut sort, &[3, 1, 2, 1], 32, "after errors");
        // A zero-capacity sort exists and sorts nothing.
        let mut empty = RadixSort::new(&ctx, 0).unwrap();
        assert!(matches!(empty.sort(&[1], &[1], 32, SortScope::Global), Err(Error::Invalid(_))));
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn throughput_of_one_million_keys() {
    let ctx = common::context();
    {
        let n = 1 << 20;
        let mut sort = RadixSort::new(&ctx, n).unwrap();
        for scope in [SortScope::Global, SortScope::Local] {
            let mkeys = sort.throughput(n, 32, scope, 3).unwrap();
            assert!(mkeys.is_finite() && mkeys > 0.0);
            eprintln!("radix sort {scope:?}, {n} keys, 32 bits, {} (subgroup {}, block {}): {mkeys:.1} Mkeys/s",
                ctx.info.name, ctx.info.subgroup_size, sort.block_size());
        }
        let mkeys = sort.throughput(n, 16, SortScope::Global, 3).unwrap();
        eprintln!("radix sort Global, {n} keys, 16 bits: {mkeys:.1} Mkeys/s");
    }
    common::assert_validation_clean(&ctx);
}

/// Cost per digit pass: 8, 16 and 32 key bits in both scopes (`--ignored`; slow on lavapipe).
#[test]
#[ignore]
fn throughput_by_key_bits() {
    let ctx = common::context();
    {
        let n = 1 << 20;
        let mut sort = RadixSort::new(&ctx, n).unwrap();
        for scope in [SortScope::Global, SortScope::Local] {
            for bits in [8u32, 16, 32] {
                let mkeys = sort.throughput(n, bits, scope, 3).unwrap();
                eprintln!("radix sort {scope:?}, {n} keys, {bits} bits: {mkeys:.2} Mkeys/s ({:.1} ms)", n as f64 / mkeys * 1e-3);
            }
        }
    }
}
