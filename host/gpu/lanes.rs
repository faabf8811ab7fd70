//! lavapipe's SIMD width: four or eight lanes, by what a scene spends its time on.
//!
//! llvmpipe, the compiler under lavapipe, runs a compute shader over `LP_NATIVE_VECTOR_WIDTH`
//! bits of lanes (256 on AVX2 machines: 8 f32 lanes). At 128 bits (4 lanes) it compiles
//! every raywave kernel in about half the time, which is most of a cold start, and most
//! scenes trace as fast or faster; scenes whose time goes in root finding (implicit
//! surfaces, blobs) run 14-34% slower (docs/benchmarks.md, "Four or eight SIMD lanes").
//! So the process asks for what its scene prefers (`render::cpu_lanes`), or 4 lanes when
//! nothing was asked, before its first Vulkan instance: llvmpipe reads the variable once,
//! when the driver loads. A user's own value wins (`LP_NATIVE_VECTOR_WIDTH=256` or `=128`).
//!
//! Mesa's shader cache leaves the width out of its key, so code compiled at one width
//! would be found by a process at the other. Each kernel's SPIR-V therefore carries the
//! width in effect (`tagged`), which keeps the two apart in the cache.

use std::sync::Once;

/// The driver's variable.
pub const VAR: &str = "LP_NATIVE_VECTOR_WIDTH";
/// What raywave sets when the variable is unset and nothing else was asked: 4 lanes of f32.
pub const DEFAULT_BITS: &str = "128";

static CHOOSE: Once = Once::new();

/// Set the variable for `lanes` f32 lanes (8 or more: 256 bits; else `DEFAULT_BITS`) if
/// the process has none; once, at raywave's first Vulkan loader call (`load_entry`): the
/// driver reads it when it loads, with the first instance. Later requests change nothing.
pub(super) fn choose(lanes: Option<u32>) {
    CHOOSE.call_once(|| {
        if std::env::var_os(VAR).is_none() {
            let bits = if lanes.is_some_and(|l| l >= 8) { "256" } else { DEFAULT_BITS };
            // The one write to the environment: made before raywave's first Vulkan
            // instance, so no driver thread of ours reads the environment meanwhile.
            std::env::set_var(VAR, bits);
        }
    });
}

/// The vector width llvmpipe compiles for in this process, as the variable gives it
/// (None before the first Vulkan instance, or when unset).
pub fn vector_bits() -> Option<String> {
    std::env::var(VAR).ok()
}

/// `spirv` with an `OpSourceExtension` naming `tag` among its debug instructions: the
/// same code, another module hash (what Mesa's shader cache keys on). It goes right
/// after the entry points and execution modes, where the debug section starts.
pub(super) fn tagged(spirv: &[u32], tag: &str) -> Vec<u32> {
    const OP_SOURCE_EXTENSION: u32 = 4;
    // Instructions that precede the debug section (SPIR-V 2.4, logical layout).
    const BEFORE_DEBUG: [u32; 7] = [
        17,  // OpCapability
        10,  // OpExtension
        11,  // OpExtInstImport
        14,  // OpMemoryModel
        15,  // OpEntryPoint
        16,  // OpExecutionMode
        331, // OpExecutionModeId
    ];
    let mut at = 5.min(spirv.len());
    while at < spirv.len() {
        let count = (spirv[at] >> 16) as usize;
        if count == 0 || at + count > spirv.len() || !BEFORE_DEBUG.contains(&(spirv[at] & 0xffff)) {
            break;
        }
        at += count;
    }
    // A literal string: UTF-8, NUL-terminated, padded with NULs to whole words.
    let mut bytes = tag.as_bytes().to_vec();
    bytes.push(0);
    bytes.resize(bytes.len().div_ceil(4) * 4, 0);
    let words: Vec<u32> = bytes.chunks(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    let mut out = Vec::with_capacity(spirv.len() + 1 + words.len());
    out.extend_from_slice(&spirv[..at]);
    out.push(((1 + words.len() as u32) << 16) | OP_SOURCE_EXTENSION);
    out.extend_from_slice(&words);
    out.extend_from_slice(&spirv[at..]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The opcodes of a module's instructions, checking that their lengths tile it.
    fn opcodes(words: &[u32]) -> Vec<u32> {
        let mut ops = Vec::new();
        let mut i = 5;
        while i < words.len() {
            let count = (words[i] >> 16) as usize;
            assert!(count > 0 && i + count <= words.len(), "instruction at word {i} overruns the module");
            ops.push(words[i] & 0xffff);
            i += count;
        }
        assert_eq!(i, words.len());
        ops
    }

    fn kernel_spirv() -> Vec<u32> {
        let src = "@group(0) @binding(0) var<storage, read_write> a: array<u32>;\n\
                   @compute @workgroup_size(64) fn main(@builtin(global_invocation_id) g: vec3<u32>) { a[g.x] = 1u; }";
        let module = naga::front::wgsl::parse_str(src).unwrap();
        let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
            .validate(&module)
            .unwrap();
        naga::back::spv::write_vec(&module, &info, &naga::back::spv::Options::default(), None).unwrap()
    }

    #[test]
    fn the_tag_lands_where_the_debug_section_starts() {
        let spirv = kernel_spirv();
        let tagged = tagged(&spirv, "raywave LP_NATIVE_VECTOR_WIDTH=128");
        let (before, after) = (opcodes(&spirv), opcodes(&tagged));
        // One instruction more, an OpSourceExtension, right after the execution modes.
        let at = after.iter().position(|&op| op == 4).expect("an OpSourceExtension");
        assert_eq!(after.len(), before.len() + 1);
        assert_eq!([&after[..at], &after[at + 1..]].concat(), before);
        assert!(after[..at].contains(&15) && after[..at].contains(&16), "after OpEntryPoint and OpExecutionMode");
        assert!(!after[at + 1..].iter().any(|op| [15, 16, 17, 14].contains(op)));
        // The string, NUL-terminated, in whole words.
        let bytes: Vec<u8> = tagged.iter().flat_map(|w| w.to_le_bytes()).collect();
        let text = b"raywave LP_NATIVE_VECTOR_WIDTH=128\0";
        assert!(bytes.windows(text.len()).any(|w| w == text));
        // Other tags give other modules; the same tag the same one.
        assert_ne!(tagged, super::tagged(&spirv, "raywave LP_NATIVE_VECTOR_WIDTH=256"));
        assert_eq!(tagged, super::tagged(&spirv, "raywave LP_NATIVE_VECTOR_WIDTH=128"));
    }

    #[test]
    fn tags_of_every_length_pad_to_whole_words() {
        let spirv = kernel_spirv();
        for len in 0..9 {
            let tag = "x".repeat(len);
            let tagged = tagged(&spirv, &tag);
            // len bytes and a NUL, rounded up to words, plus the opcode word.
            assert_eq!(tagged.len(), spirv.len() + 1 + (len + 1).div_ceil(4));
            opcodes(&tagged);
        }
    }
}
