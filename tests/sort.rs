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

/// The CPU answer of the local scope: each block of `block` pairs stably sorted on its own.
fn cpu_local_sort(keys: &[u32], values: &[u32], key_bits: u32, block: usize) -> (Vec<u32>, Vec<u32>) {
    let (mut out_keys, mut out_values) = (Vec::with_capacity(keys.len()), Vec::with_capacity(keys.len()));
    for start in (0..keys.len()).step_by(block) {
        let end = (start + block).min(keys.len());
        let (bk, bv) = cpu_sort(&keys[start..end], &values[start..end], key_bits);
        out_keys.extend(bk);
        out_values.extend(bv);
    }
    (out_keys, out_values)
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
            let (expected_keys, expected_values) = cpu_local_sort(&keys, &values, key_bits, block);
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

/// A measurement, not a check (`cargo test --release --test sort -- --ignored --nocapture`).
#[test]
#[ignore]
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

/// The CPU answer for `SortScope::Ballot` (the bin rule of src/render/sort.rs, written out
/// again here): per block, the BALLOT_BIN_BITS bits of the masked key that end at the highest
/// bit where the block's keys differ, and a stable sort of the block by that bin.
fn cpu_ballot_bins(keys: &[u32], values: &[u32], key_bits: u32, block: usize) -> (Vec<u32>, Vec<u32>) {
    use strahl::render::sort::{BALLOT_BINS, BALLOT_BIN_BITS};
    let m = mask(key_bits);
    let (mut out_keys, mut out_values) = (Vec::with_capacity(keys.len()), Vec::with_capacity(keys.len()));
    for start in (0..keys.len()).step_by(block) {
        let end = (start + block).min(keys.len());
        let first = keys[start] & m;
        let differ = keys[start..end].iter().fold(0u32, |acc, &k| acc | ((k & m) ^ first));
        let shift = if differ == 0 { 0 } else { (32 - differ.leading_zeros()).saturating_sub(BALLOT_BIN_BITS) };
        let mut pairs: Vec<(u32, u32)> = keys[start..end].iter().copied().zip(values[start..end].iter().copied()).collect();
        pairs.sort_by_key(|&(k, _)| ((k & m) >> shift) & (BALLOT_BINS - 1)); // stable
        for (k, v) in pairs {
            out_keys.push(k);
            out_values.push(v);
        }
    }
    (out_keys, out_values)
}

fn check_ballot(sort: &mut RadixSort, keys: &[u32], key_bits: u32, what: &str) {
    let n = keys.len();
    let values: Vec<u32> = (0..n as u32).collect();
    let (k, v) = sort.sort(keys, &values, key_bits, SortScope::Ballot).unwrap();
    let block = sort.block_size() as usize;
    let (ek, ev) = cpu_ballot_bins(keys, &values, key_bits, block);
    // Each block is a permutation of itself (values are the original indices).
    for start in (0..n).step_by(block) {
        let end = (start + block).min(n);
        let mut got = v[start..end].to_vec();
        got.sort_unstable();
        assert!(got == (start as u32..end as u32).collect::<Vec<_>>(), "{what}: block at {start} is not a permutation of itself (n = {n}, key_bits = {key_bits})");
    }
    assert!(v == ev, "{what}: ballot binning differs from the CPU stable bin sort (n = {n}, key_bits = {key_bits})");
    assert!(k == ek, "{what}: keys differ from the CPU stable bin sort (n = {n}, key_bits = {key_bits})");
}

#[test]
fn ballot_binning_matches_cpu_stable_bin_sort() {
    let ctx = common::context();
    {
        let mut sort = RadixSort::new(&ctx, 200_000).unwrap();
        let block = sort.block_size() as usize;
        let mut rng = Rng(0x00b4_1107);
        // Odd lengths: partial last blocks and partial subgroups within them.
        for n in [1usize, 2, 3, 7, 9, 255, 257, block - 1, block, block + 1, 3 * block + 5, 99_999] {
            let keys: Vec<u32> = (0..n).map(|_| rng.next()).collect();
            check_ballot(&mut sort, &keys, 32, "random");
        }
        let n = 150_001;
        let random: Vec<u32> = (0..n).map(|_| rng.next()).collect();
        let mut sorted = random.clone();
        sorted.sort();
        check_ballot(&mut sort, &sorted, 32, "already sorted");
        let reversed: Vec<u32> = sorted.iter().rev().copied().collect();
        check_ballot(&mut sort, &reversed, 32, "reversed");
        check_ballot(&mut sort, &vec![0xdead_beef; n], 32, "all equal");
        check_ballot(&mut sort, &vec![u32::MAX; 4099], 32, "all ones");
        // Keys that vary only in a few low bits (the bounce strategy's 1..6), in a narrow range
        // high up (spatial keys of one region), with one outlier per block (misses), and short
        // or unmasked keys where only the low key_bits count.
        let small: Vec<u32> = (0..n).map(|_| 1 + rng.next() % 6).collect();
        check_ballot(&mut sort, &small, 8, "bounce-like keys");
        let narrow: Vec<u32> = (0..n).map(|_| 0x5a00_0000 | (rng.next() & 0x00ff_f000)).collect();
        check_ballot(&mut sort, &narrow, 32, "narrow range");
        let outliers: Vec<u32> = (0..n).map(|i| if i % 613 == 0 { u32::MAX } else { rng.next() >> 8 }).collect();
        check_ballot(&mut sort, &outliers, 32, "outliers");
        for key_bits in [1u32, 3, 4, 5, 12, 31] {
            let keys: Vec<u32> = (0..20_003).map(|_| rng.next()).collect();
            check_ballot(&mut sort, &keys, key_bits, "unmasked keys");
        }
        // Random 32-bit keys differ in bit 31 in any block: the bins are the top 4 bits, so the
        // result is sorted by key >> 28 within each block.
        let keys: Vec<u32> = (0..10_000).map(|_| rng.next()).collect();
        let values: Vec<u32> = (0..10_000).collect();
        let (k, _) = sort.sort(&keys, &values, 32, SortScope::Ballot).unwrap();
        for chunk in k.chunks(block) {
            assert!(chunk.windows(2).all(|w| w[0] >> 28 <= w[1] >> 28), "random keys: not ordered by their top 4 bits within a block");
        }
        assert!(matches!(sort.sort(&keys[..10], &values[..10], 33, SortScope::Ballot), Err(Error::Invalid(_))));
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn subgroup_size_is_reported_and_checked() {
    let ctx = common::context();
    {
        let info = &ctx.info;
        let default = RadixSort::new(&ctx, 5000).unwrap();
        assert_eq!(default.subgroup_size(), info.subgroup_size);
        assert_eq!(default.subgroup_size_required(), ctx.subgroup_size_control_enabled());
        assert_eq!(default.block_size(), (16 * info.subgroup_size).min(256) * 8);
        eprintln!("{}: default subgroup size {}, control {:?}", info.name, info.subgroup_size, info.subgroup_size_control);
        match info.subgroup_size_control.filter(|c| c.compute()) {
            Some(c) => {
                assert!(c.min_size <= info.subgroup_size && info.subgroup_size <= c.max_size, "{c:?}");
                assert!(ctx.subgroup_size_control_enabled());
                // Every supported size: the sort's workgroup follows it and the sort still
                // sorts (lavapipe and NVIDIA offer one size, so this is one pass there).
                let mut size = c.min_size;
                while size <= c.max_size {
                    let mut sort = RadixSort::with_subgroup_size(&ctx, 5000, Some(size)).unwrap();
                    assert_eq!((sort.subgroup_size(), sort.subgroup_size_required()), (size, true));
                    let keys: Vec<u32> = (0..5000u32).map(|i| i.wrapping_mul(2_654_435_761)).collect();
                    check_global(&mut sort, &keys, 32, "required subgroup size");
                    check_ballot(&mut sort, &keys, 32, "required subgroup size");
                    size *= 2;
                }
                // Sizes the device does not offer: clear errors, no validation message.
                for bad in [c.min_size / 2, c.max_size * 2, c.min_size + 1, 0] {
                    if bad >= c.min_size && bad <= c.max_size && bad.is_power_of_two() {
                        continue;
                    }
                    let e = RadixSort::with_subgroup_size(&ctx, 5000, Some(bad)).err();
                    assert!(matches!(e, Some(Error::Invalid(_))), "size {bad}: {e:?}");
                }
            }
            None => {
                assert!(!default.subgroup_size_required());
                let e = RadixSort::with_subgroup_size(&ctx, 5000, Some(info.subgroup_size)).err();
                assert!(matches!(e, Some(Error::NoDevice(_))), "{e:?}");
            }
        }
    }
    common::assert_validation_clean(&ctx);
}

/// The ballot pass against the local and global radix sorts on 640×480 keys (one per pixel of
/// the default render), median of 5 GPU-timed runs each. On lavapipe the numbers are only good
/// as ratios within one run.
/// A measurement, not a check (`cargo test --release --test sort -- --ignored --nocapture`).
#[test]
#[ignore]
fn ballot_binning_against_sorts_at_640x480() {
    let ctx = common::context();
    {
        let n = 640 * 480;
        let mut sort = RadixSort::new(&ctx, n).unwrap();
        for bits in [32u32, 8] {
            let mut line = format!("{n} keys, {bits} bits on {} (subgroup {}, block {}):", ctx.info.name, sort.subgroup_size(), sort.block_size());
            for scope in SortScope::ALL {
                let mkeys = sort.throughput(n, bits, scope, 5).unwrap();
                assert!(mkeys.is_finite() && mkeys > 0.0);
                line += &format!(" {} {:.2} ms ({mkeys:.1} Mkeys/s);", scope.name(), n as f64 / mkeys * 1e-3);
            }
            eprintln!("{line}");
        }
    }
    common::assert_validation_clean(&ctx);
}

/// A host device for `Context::from_raw`, with or without VK_EXT_subgroup_size_control enabled:
/// the host says which through `DeviceFeatures::subgroup_size_control`, and strahl requires a
/// subgroup size only when it is set (a size asked otherwise is refused, never a validation error).
#[test]
fn host_devices_report_subgroup_size_control() {
    use ash::vk;
    use strahl::embed::DeviceFeatures;
    use strahl::gpu::{Context, RawContext};
    let _guard = common::gpu_lock();
    let entry = unsafe { ash::Entry::load() }.unwrap();
    let layer = c"VK_LAYER_KHRONOS_validation";
    let validation = unsafe { entry.enumerate_instance_layer_properties() }.unwrap().iter().any(|l| l.layer_name_as_c_str() == Ok(layer));
    let layers: Vec<*const i8> = if validation { vec![layer.as_ptr()] } else { vec![] };
    let instance_extensions = [ash::ext::debug_utils::NAME.as_ptr()];
    let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_2);
    let instance = unsafe {
        entry.create_instance(&vk::InstanceCreateInfo::default().application_info(&app).enabled_layer_names(&layers).enabled_extension_names(&instance_extensions), None)
    }
    .unwrap();
    let pd = unsafe { instance.enumerate_physical_devices() }.unwrap()[0];
    let family = unsafe { instance.get_physical_device_queue_family_properties(pd) }.iter().position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE)).unwrap() as u32;
    let offered = unsafe { instance.enumerate_device_extension_properties(pd) }
        .unwrap()
        .iter()
        .any(|e| e.extension_name_as_c_str() == Ok(ash::ext::subgroup_size_control::NAME));
    let mut supported = vk::PhysicalDeviceSubgroupSizeControlFeatures::default();
    if offered {
        let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut supported);
        unsafe { instance.get_physical_device_features2(pd, &mut f2) };
    }
    let can_enable = offered && supported.subgroup_size_control == vk::TRUE && supported.compute_full_subgroups == vk::TRUE;
    let default_size = strahl::gpu::list_devices().unwrap()[0].subgroup_size;
    for enable in [false, true] {
        if enable && !can_enable {
            eprintln!("the device cannot enable subgroupSizeControl and computeFullSubgroups: only the disabled case runs");
            continue;
        }
        let features = DeviceFeatures { subgroup_size_control: enable, ..DeviceFeatures::to_enable(&unsafe { DeviceFeatures::supported(&instance, pd) }).unwrap() };
        let extensions: Vec<*const i8> = if enable { vec![ash::ext::subgroup_size_control::NAME.as_ptr()] } else { vec![] };
        let core = features.core();
        let mut vulkan12 = features.vulkan12();
        let mut size_control = vk::PhysicalDeviceSubgroupSizeControlFeatures::default().subgroup_size_control(true).compute_full_subgroups(true);
        let priorities = [1.0];
        let queues = [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&priorities)];
        let mut info = vk::DeviceCreateInfo::default().queue_create_infos(&queues).enabled_extension_names(&extensions).enabled_features(&core).push_next(&mut vulkan12);
        if enable {
            info = info.push_next(&mut size_control);
        }
        let device = unsafe { instance.create_device(pd, &info, None) }.unwrap();
        let queue = unsafe { device.get_device_queue(family, 0) };
        let raw = RawContext {
            entry: entry.clone(),
            instance: instance.clone(),
            physical_device: pd,
            device: device.clone(),
            features,
            queue_family: family,
            queue,
            allocator: None,
            debug_utils: true,
            validation,
        };
        {
            // SAFETY: the device was created just above with `features` (and, with `enable`, the
            // extension and its features) enabled; it outlives the context.
            let ctx = unsafe { Context::from_raw(raw) }.unwrap();
            assert_eq!(ctx.subgroup_size_control_enabled(), enable);
            let sort = RadixSort::new(&ctx, 3000).unwrap();
            assert_eq!((sort.subgroup_size(), sort.subgroup_size_required()), (default_size, enable));
            drop(sort);
            let asked = RadixSort::with_subgroup_size(&ctx, 3000, Some(default_size));
            if enable {
                let mut sort = asked.unwrap();
                let keys: Vec<u32> = (0..3000u32).map(|i| i.wrapping_mul(0x9e37_79b9) >> 7).collect();
                check_global(&mut sort, &keys, 32, "host device, required size");
                check_ballot(&mut sort, &keys, 32, "host device, required size");
            } else {
                assert!(matches!(asked.err(), Some(Error::NoDevice(_))), "a size asked of a host device without subgroup size control");
                // The driver's choice: the sorts still work.
                let mut sort = RadixSort::new(&ctx, 3000).unwrap();
                let keys: Vec<u32> = (0..3000u32).map(|i| i.wrapping_mul(0x9e37_79b9) >> 7).collect();
                check_ballot(&mut sort, &keys, 32, "host device, driver's size");
            }
            common::assert_validation_clean(&ctx);
        }
        unsafe { device.destroy_device(None) };
    }
    unsafe { instance.destroy_instance(None) };
}

/// The expected result of a `scope` sort of the first `live` pairs, the rest untouched.
fn expected_prefix(keys: &[u32], values: &[u32], live: usize, block: usize, scope: SortScope) -> (Vec<u32>, Vec<u32>) {
    let (mut k, mut v) = match scope {
        SortScope::Global => cpu_sort(&keys[..live], &values[..live], 32),
        SortScope::Ballot => cpu_ballot_bins(&keys[..live], &values[..live], 32, block),
        SortScope::Local => cpu_local_sort(&keys[..live], &values[..live], 32, block),
    };
    k.extend_from_slice(&keys[live..]);
    v.extend_from_slice(&values[live..]);
    (k, v)
}

#[test]
fn counted_sort_takes_only_the_count_in_a_buffer() {
    // The wavefront's use: dispatches sized for every path, the count of live ones read from a
    // GPU counter. Pairs at or past the count must stay where they are, in every scope.
    use ash::vk;
    use strahl::gpu::Buffer;
    let ctx = common::context();
    {
        let n = 20_000usize;
        let sort = RadixSort::new(&ctx, n as u32).unwrap();
        let block = sort.block_size() as usize;
        let mut rng = Rng(0xc0ffee);
        let keys: Vec<u32> = (0..n).map(|_| rng.next()).collect();
        let values: Vec<u32> = (0..n as u32).collect();
        for live in [0usize, 1, block - 1, block + 3, 3 * block, 12_345, n, n + 7] {
            for scope in [SortScope::Global, SortScope::Local, SortScope::Ballot] {
                // The count sits at byte 4 of its buffer, after a word the sort must not read.
                let words = [u32::MAX, live as u32];
                let counter = Buffer::with_data(&ctx, "test sort count", bytemuck::cast_slice(&words), vk::BufferUsageFlags::TRANSFER_SRC).unwrap();
                sort.keys().upload(&ctx, bytemuck::cast_slice(&keys)).unwrap();
                sort.values().upload(&ctx, bytemuck::cast_slice(&values)).unwrap();
                ctx.submit_and_wait("counted sort", |cmd| {
                    // The uploads' transfer writes before the sort's copy and shader reads.
                    let b = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::TRANSFER_WRITE).dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::TRANSFER_READ)];
                    unsafe {
                        ctx.device.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                            vk::DependencyFlags::empty(), &b, &[], &[]);
                    }
                    sort.record_counted(cmd, n as u32, counter.raw, 4, 32, scope);
                })
                .unwrap();
                counter.destroy(&ctx);
                let k: Vec<u32> = bytemuck::pod_collect_to_vec(&sort.keys().download(&ctx, 4 * n as u64).unwrap());
                let v: Vec<u32> = bytemuck::pod_collect_to_vec(&sort.values().download(&ctx, 4 * n as u64).unwrap());
                let (ek, ev) = expected_prefix(&keys, &values, live.min(n), block, scope);
                assert!(k == ek, "{scope:?} sort of a GPU count of {live} of {n}: keys differ");
                assert!(v == ev, "{scope:?} sort of a GPU count of {live} of {n}: values differ");
            }
        }
    }
    common::assert_validation_clean(&ctx);
}
