//! The contract between the host and the WGSL: every struct the two share is declared once per
//! side with the same member names, and every buffer is bound by the name its WGSL gives it.
//! A unit test reflects the shaders with naga and checks sizes, offsets, bindings and shared
//! constants against the declarations here, so a drift fails a test instead of bending a
//! gradient.

/// A Rust struct laid out like the WGSL struct it mirrors (read by the layout tests).
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) trait ShaderStruct: bytemuck::Pod {
    /// The WGSL struct's name.
    const WGSL: &'static str;
    /// Members as (name, byte offset, byte size), in declaration order; names starting with `_`
    /// are host-side padding that the WGSL leaves implicit (only after the last WGSL member).
    const MEMBERS: &'static [(&'static str, usize, usize)];
}

/// Declares a `#[repr(C)]` Pod struct and its [`ShaderStruct`] description.
macro_rules! shader_struct {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident as $wgsl:literal {
            $($(#[$fmeta:meta])* $field:ident : $ty:ty),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
        $vis struct $name {
            $($(#[$fmeta])* pub $field: $ty),*
        }
        impl $crate::layout::ShaderStruct for $name {
            const WGSL: &'static str = $wgsl;
            const MEMBERS: &'static [(&'static str, usize, usize)] = &[$((
                stringify!($field),
                std::mem::offset_of!($name, $field),
                std::mem::size_of::<$ty>(),
            )),*];
        }
    };
}
pub(crate) use shader_struct;

/// A WGSL module's buffers, by name, in declaration order: binding `i` is `bindings[i]`.
pub(crate) struct Module {
    pub file: &'static str,
    pub source: &'static str,
    pub bindings: &'static [&'static str],
}

impl Module {
    /// The binding number of the buffer `name`.
    pub fn binding(&self, name: &str) -> u32 {
        self.bindings
            .iter()
            .position(|b| *b == name)
            .unwrap_or_else(|| panic!("{} declares no buffer named {name}", self.file))
            as u32
    }
}

/// One compute pipeline: a module's entry point and the buffers it uses.
pub(crate) struct Pass {
    pub module: &'static Module,
    pub entry: &'static str,
    pub uses: &'static [&'static str],
}

#[cfg(test)]
pub(crate) mod check {
    use std::collections::BTreeSet;

    use super::{Pass, ShaderStruct};

    pub fn parse(name: &str, src: &str) -> (naga::Module, naga::valid::ModuleInfo) {
        let module = naga::front::wgsl::parse_str(src)
            .unwrap_or_else(|e| panic!("{}", e.emit_to_string_with_path(src, name)));
        let info = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}", e.emit_to_string_with_path(src, name)));
        (module, info)
    }

    /// The Rust struct `T` has the size, member names, offsets and sizes of its WGSL struct in
    /// `src`.
    pub fn same_struct<T: ShaderStruct>(file: &str, src: &str) {
        let (module, _) = parse(file, src);
        let (_, ty) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(T::WGSL))
            .unwrap_or_else(|| panic!("{file} declares no struct {}", T::WGSL));
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            panic!("{} in {file} is not a struct", T::WGSL);
        };
        let name = T::WGSL;
        assert_eq!(
            std::mem::size_of::<T>(),
            *span as usize,
            "{name}: Rust size against WGSL size in {file}"
        );
        let host: Vec<_> = T::MEMBERS
            .iter()
            .filter(|(n, _, _)| !n.starts_with('_'))
            .collect();
        let wgsl: Vec<(String, usize, usize)> = members
            .iter()
            .map(|m| {
                let size = module.types[m.ty].inner.size(module.to_ctx()) as usize;
                (m.name.clone().unwrap_or_default(), m.offset as usize, size)
            })
            .collect();
        assert_eq!(
            host.len(),
            wgsl.len(),
            "{name}: Rust members {host:?} against WGSL {wgsl:?} in {file}"
        );
        for ((hn, ho, hs), (wn, wo, ws)) in host.iter().zip(&wgsl) {
            assert_eq!(
                (*hn, *ho, *hs),
                (wn.as_str(), *wo, *ws),
                "{name}: member (name, offset, size) in Rust against {file}"
            );
        }
        let end = wgsl.last().map_or(0, |(_, o, s)| o + s);
        for (n, o, _) in T::MEMBERS.iter().filter(|(n, _, _)| n.starts_with('_')) {
            assert!(
                *o >= end,
                "{name}: padding {n} lies inside the WGSL members"
            );
        }
    }

    /// Every pass's module declares its buffers in binding order under the names the host
    /// binds them by, and each entry point uses exactly the buffers its pass binds.
    pub fn same_bindings(passes: &[Pass]) {
        for pass in passes {
            let m = pass.module;
            let (module, info) = parse(m.file, m.source);
            let declared: Vec<(String, u32)> = module
                .global_variables
                .iter()
                .filter_map(|(_, g)| {
                    let b = g.binding.as_ref()?;
                    assert_eq!(b.group, 0, "{}: {:?} is not in group 0", m.file, g.name);
                    Some((g.name.clone().unwrap_or_default(), b.binding))
                })
                .collect();
            let expected: Vec<(String, u32)> = m
                .bindings
                .iter()
                .enumerate()
                .map(|(i, n)| (n.to_string(), i as u32))
                .collect();
            assert_eq!(
                declared, expected,
                "{}: buffers (name, binding) in declaration order against the host's table",
                m.file
            );
            let (index, _) = module
                .entry_points
                .iter()
                .enumerate()
                .find(|(_, e)| e.name == pass.entry)
                .unwrap_or_else(|| panic!("{} has no entry point {}", m.file, pass.entry));
            let function = info.get_entry_point(index);
            let used: BTreeSet<String> = module
                .global_variables
                .iter()
                .filter(|(h, g)| g.binding.is_some() && !function[*h].is_empty())
                .map(|(_, g)| g.name.clone().unwrap_or_default())
                .collect();
            let bound: BTreeSet<String> = pass.uses.iter().map(|s| s.to_string()).collect();
            assert_eq!(
                used, bound,
                "{}::{}: buffers the entry point uses against those the host binds",
                m.file, pass.entry
            );
        }
    }

    /// The WGSL constant `name` in `src`, as a u32 or f32 (widened to f64).
    pub fn constant(file: &str, src: &str, name: &str) -> f64 {
        let (module, _) = parse(file, src);
        let (_, c) = module
            .constants
            .iter()
            .find(|(_, c)| c.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("{file} declares no constant {name}"));
        match module.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::U32(v)) => v as f64,
            naga::Expression::Literal(naga::Literal::F32(v)) => v as f64,
            ref other => panic!("{file}: {name} is {other:?}, not a u32 or f32 literal"),
        }
    }
}
