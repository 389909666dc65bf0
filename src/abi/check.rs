//! The seam check: a kernel's SPIR-V, reflected, against the interface the Rust side declares
//! for it ([`KernelAbi`], tabled in [`super::kernels::KERNELS`]).
//!
//! `build.rs` runs it on every compiled kernel, so a mismatch fails the build with one line
//! per problem, each naming the kernel and the binding or field. The check reads the names
//! of blocks and members, so it needs SPIR-V that kept its debug names
//! (`GlslCompiler::keeping_names`); optimization strips them but never moves a member.
//!
//! What must agree:
//! - bindings: every descriptor the SPIR-V declares is in [`KernelAbi::bindings`] with the
//!   same set, binding, kind and name (the GLSL block name, or the instance or variable
//!   name), and every declared binding is in the SPIR-V;
//! - blocks (the push-constant block, and each uniform block in [`KernelAbi::uniforms`]):
//!   every member by name, with its byte offset and size, both ways; and the block's size,
//!   defined as its size as a GLSL struct: the end of its last member rounded up to the
//!   block's alignment (its largest member alignment, std430 for push constants, at least 16
//!   for std140 uniform blocks). A `#[repr(C)]` mirror with the same member alignments, or
//!   one padded explicitly to that size, has that `size_of`.
//!
//! Like the rest of `src/abi/`, this file is included by `build.rs`: no `crate::` paths, and
//! no dependency the build script lacks (it has `rspirv`).

use std::collections::HashMap;

use rspirv::dr::{Instruction, Operand};
use rspirv::spirv::{Decoration, Op, StorageClass};

use super::interface::{BlockAbi, DescriptorKind, KernelAbi};

/// Checks every compiled kernel (name, SPIR-V words) against its entry in `table`; also
/// reports kernels without an entry and entries without a kernel.
pub fn check_library<'a>(
    kernels: impl IntoIterator<Item = (&'a str, &'a [u32])>,
    table: &[KernelAbi],
) -> Result<(), Vec<String>> {
    let mut problems = Vec::new();
    let mut compiled = Vec::new();
    for (i, entry) in table.iter().enumerate() {
        if table[..i].iter().any(|e| e.kernel == entry.kernel) {
            problems.push(format!("kernel `{}` has two entries in src/abi/kernels.rs", entry.kernel));
        }
    }
    for (name, words) in kernels {
        compiled.push(name);
        match table.iter().find(|e| e.kernel == name) {
            Some(abi) => {
                if let Err(mut found) = check_kernel(words, abi) {
                    problems.append(&mut found);
                }
            }
            None => problems.push(format!("kernel `{name}` has no entry in src/abi/kernels.rs")),
        }
    }
    for entry in table.iter().filter(|e| !compiled.contains(&e.kernel)) {
        problems.push(format!(
            "kernel `{}` has an entry in src/abi/kernels.rs but no compiled kernel of that name",
            entry.kernel
        ));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems)
    }
}

/// Compares one kernel's SPIR-V with its declared interface; every mismatch is one line that
/// names the kernel and the binding or field.
pub fn check_kernel(spirv: &[u32], abi: &KernelAbi) -> Result<(), Vec<String>> {
    let k = abi.kernel;
    let reflected = Reflection::of(spirv).map_err(|e| vec![format!("kernel `{k}`: {e}")])?;
    let mut problems = Vec::new();
    check_bindings(&reflected, abi, &mut problems);
    match (&reflected.push, &abi.push) {
        (None, None) => {}
        (Some(block), None) => problems.push(format!(
            "kernel `{k}`: push-constant block `{}` ({} bytes) in SPIR-V, none in src/abi/kernels.rs",
            block.name, block.size
        )),
        (None, Some(rust)) => problems.push(format!(
            "kernel `{k}`: push constants {} in src/abi/kernels.rs, no push-constant block in SPIR-V",
            rust.rust_type
        )),
        (Some(block), Some(rust)) => check_block(k, "push constant", "std430", block, rust, &mut problems),
    }
    for (binding, rust) in abi.uniforms {
        let block = reflected
            .bindings
            .iter()
            .find(|b| b.binding == *binding && b.kind == Ok(DescriptorKind::UniformBuffer));
        match block.and_then(|b| b.block.as_ref()) {
            Some(block) => {
                let what = format!("uniform `{}` member", block.name);
                check_block(k, &what, "std140", block, rust, &mut problems);
            }
            None => problems.push(format!(
                "kernel `{k}`: uniform block {} at binding {binding} in src/abi/kernels.rs, \
                 no uniform buffer at that binding in SPIR-V",
                rust.rust_type
            )),
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems)
    }
}

fn check_bindings(reflected: &Reflection, abi: &KernelAbi, problems: &mut Vec<String>) {
    let k = abi.kernel;
    for (i, rust) in abi.bindings.iter().enumerate() {
        if abi.bindings[..i].iter().any(|b| (b.set, b.binding) == (rust.set, rust.binding)) {
            problems.push(format!(
                "kernel `{k}`: {} is listed twice in src/abi/kernels.rs",
                slot(rust.set, rust.binding)
            ));
        }
    }
    for found in &reflected.bindings {
        let at = slot(found.set, found.binding);
        let label = found.names.first().map(String::as_str).unwrap_or("");
        let Some(rust) = abi.bindings.iter().find(|b| (b.set, b.binding) == (found.set, found.binding))
        else {
            problems.push(format!(
                "kernel `{k}`: {at} `{label}` ({}) in SPIR-V has no entry in src/abi/kernels.rs",
                kind_text(found.kind)
            ));
            continue;
        };
        match found.kind {
            Ok(kind) if kind == rust.kind => {}
            _ => problems.push(format!(
                "kernel `{k}`: {at} `{label}` is a {} in SPIR-V, a {} in src/abi/kernels.rs",
                kind_text(found.kind),
                kind_text(Ok(rust.kind))
            )),
        }
        if !found.names.iter().any(|n| n == rust.name) {
            problems.push(format!(
                "kernel `{k}`: {at} is `{label}` in SPIR-V, `{}` in src/abi/kernels.rs",
                rust.name
            ));
        }
    }
    for rust in abi.bindings {
        if !reflected.bindings.iter().any(|b| (b.set, b.binding) == (rust.set, rust.binding)) {
            problems.push(format!(
                "kernel `{k}`: {} `{}` in src/abi/kernels.rs is not declared in SPIR-V",
                slot(rust.set, rust.binding),
                rust.name
            ));
        }
    }
}

/// `what` names a member in messages ("push constant", "uniform `Frame` member").
fn check_block(
    k: &str,
    what: &str,
    layout: &str,
    block: &Block,
    rust: &BlockAbi,
    problems: &mut Vec<String>,
) {
    let ty = rust.rust_type;
    if block.size != rust.size {
        problems.push(format!(
            "kernel `{k}`: block `{}` is {} bytes in SPIR-V ({layout}), {} in {ty}",
            block.name, block.size, rust.size
        ));
    }
    for member in &block.members {
        let name = &member.name;
        let Some(field) = rust.fields.iter().find(|f| f.name == name) else {
            problems.push(format!(
                "kernel `{k}`: {what} `{name}` (offset {}, {} bytes) in SPIR-V has no field in {ty}",
                member.offset, member.size
            ));
            continue;
        };
        if field.offset != member.offset {
            problems.push(format!(
                "kernel `{k}`: {what} `{name}` at offset {} in SPIR-V, {} in {ty}",
                member.offset, field.offset
            ));
        }
        if field.size != member.size {
            problems.push(format!(
                "kernel `{k}`: {what} `{name}` is {} bytes in SPIR-V, {} in {ty}",
                member.size, field.size
            ));
        }
    }
    for field in rust.fields {
        if !block.members.iter().any(|m| m.name == field.name) {
            problems.push(format!(
                "kernel `{k}`: {ty} field `{}` is not a member of block `{}` in SPIR-V",
                field.name, block.name
            ));
        }
    }
}

fn slot(set: u32, binding: u32) -> String {
    if set == 0 {
        format!("binding {binding}")
    } else {
        format!("set {set} binding {binding}")
    }
}

fn kind_text(kind: Result<DescriptorKind, &'static str>) -> &'static str {
    match kind {
        Ok(DescriptorKind::UniformBuffer) => "uniform buffer",
        Ok(DescriptorKind::StorageBuffer) => "storage buffer",
        Ok(DescriptorKind::StorageImage) => "storage image",
        Err(other) => other,
    }
}

/// A block as the SPIR-V lays it out.
#[derive(Debug)]
struct Block {
    /// The block's type name (`Push`, `Frame`).
    name: String,
    size: u32,
    members: Vec<Member>,
}

#[derive(Debug)]
struct Member {
    name: String,
    offset: u32,
    size: u32,
}

/// One descriptor binding of the SPIR-V.
#[derive(Debug)]
struct Binding {
    set: u32,
    binding: u32,
    /// A kind `DescriptorKind` cannot express is an error naming it.
    kind: Result<DescriptorKind, &'static str>,
    /// The names the GLSL gave it: block type name first, then instance or variable name.
    names: Vec<String>,
    /// A uniform block's layout.
    block: Option<Block>,
}

/// The interface of a SPIR-V module: its descriptor bindings and push-constant block.
#[derive(Debug)]
struct Reflection {
    bindings: Vec<Binding>,
    push: Option<Block>,
}

/// Decorations with their value (`None` for decorations without one), by target: an id,
/// or a struct id and member index.
type Decorations<K> = HashMap<K, Vec<(Decoration, Option<u32>)>>;

/// Lookup tables over one module's global instructions.
struct Module {
    defs: HashMap<u32, Instruction>,
    names: HashMap<u32, String>,
    member_names: HashMap<(u32, u32), String>,
    decorations: Decorations<u32>,
    member_decorations: Decorations<(u32, u32)>,
}

/// The deepest type nesting followed (SPIR-V types cannot be cyclic, but input is input).
const MAX_TYPE_DEPTH: u32 = 64;

impl Reflection {
    fn of(words: &[u32]) -> Result<Self, String> {
        let module = rspirv::dr::load_words(words).map_err(|e| format!("SPIR-V does not parse: {e}"))?;
        let m = Module::new(module);
        let mut bindings = Vec::new();
        let mut push = None;
        let mut variables: Vec<&Instruction> =
            m.defs.values().filter(|i| i.class.opcode == Op::Variable).collect();
        variables.sort_by_key(|i| i.result_id);
        for var in variables {
            let (Some(id), Some(Operand::StorageClass(class))) = (var.result_id, var.operands.first()) else {
                continue;
            };
            let pointee =
                var.result_type.and_then(|p| m.id_operand(p, 1)).ok_or("variable type is not a pointer")?;
            match class {
                StorageClass::PushConstant => {
                    if push.is_some() {
                        return Err("SPIR-V has two push-constant blocks".into());
                    }
                    push = Some(m.block(pointee, false)?);
                }
                StorageClass::Uniform | StorageClass::StorageBuffer | StorageClass::UniformConstant => {
                    bindings.push(m.binding(id, *class, pointee)?);
                }
                _ => {}
            }
        }
        Ok(Reflection { bindings, push })
    }
}

impl Module {
    fn new(module: rspirv::dr::Module) -> Self {
        let mut m = Module {
            defs: HashMap::new(),
            names: HashMap::new(),
            member_names: HashMap::new(),
            decorations: HashMap::new(),
            member_decorations: HashMap::new(),
        };
        for inst in module.debug_names {
            match (inst.class.opcode, inst.operands.as_slice()) {
                (Op::Name, [Operand::IdRef(id), Operand::LiteralString(name)]) => {
                    m.names.insert(*id, name.clone());
                }
                (
                    Op::MemberName,
                    [Operand::IdRef(id), Operand::LiteralBit32(i), Operand::LiteralString(name)],
                ) => {
                    m.member_names.insert((*id, *i), name.clone());
                }
                _ => {}
            }
        }
        for inst in module.annotations {
            match (inst.class.opcode, inst.operands.as_slice()) {
                (Op::Decorate, [Operand::IdRef(id), Operand::Decoration(d), rest @ ..]) => {
                    m.decorations.entry(*id).or_default().push((*d, literal(rest)));
                }
                (
                    Op::MemberDecorate,
                    [Operand::IdRef(id), Operand::LiteralBit32(i), Operand::Decoration(d), rest @ ..],
                ) => {
                    m.member_decorations.entry((*id, *i)).or_default().push((*d, literal(rest)));
                }
                _ => {}
            }
        }
        for inst in module.types_global_values {
            if let Some(id) = inst.result_id {
                m.defs.insert(id, inst);
            }
        }
        m
    }

    fn def(&self, id: u32) -> Result<&Instruction, String> {
        self.defs.get(&id).ok_or_else(|| format!("id %{id} is not defined"))
    }

    /// The `index`th operand of the definition of `id`, when it is an id.
    fn id_operand(&self, id: u32, index: usize) -> Option<u32> {
        match self.defs.get(&id)?.operands.get(index)? {
            Operand::IdRef(r) => Some(*r),
            _ => None,
        }
    }

    fn literal_operand(&self, id: u32, index: usize) -> Result<u32, String> {
        match self.def(id)?.operands.get(index) {
            Some(Operand::LiteralBit32(v)) => Ok(*v),
            _ => Err(format!("type %{id} lacks literal operand {index}")),
        }
    }

    fn decoration(&self, id: u32, which: Decoration) -> Option<Option<u32>> {
        self.decorations.get(&id)?.iter().find(|(d, _)| *d == which).map(|(_, v)| *v)
    }

    fn member_decoration(&self, id: u32, member: u32, which: Decoration) -> Option<Option<u32>> {
        self.member_decorations.get(&(id, member))?.iter().find(|(d, _)| *d == which).map(|(_, v)| *v)
    }

    fn name(&self, id: u32) -> String {
        self.names.get(&id).cloned().unwrap_or_default()
    }

    fn binding(&self, var: u32, class: StorageClass, pointee: u32) -> Result<Binding, String> {
        let var_name = self.name(var);
        let slot =
            |d| self.decoration(var, d).flatten().ok_or(format!("descriptor `{var_name}` has no {d:?}"));
        let (set, binding) = (slot(Decoration::DescriptorSet)?, slot(Decoration::Binding)?);
        // An array of descriptors binds its element type.
        let mut ty = pointee;
        while matches!(self.def(ty)?.class.opcode, Op::TypeArray | Op::TypeRuntimeArray) {
            ty = self.id_operand(ty, 0).ok_or("array type without an element type")?;
        }
        let def = self.def(ty)?;
        let is_block = self.decoration(ty, Decoration::Block).is_some();
        let kind = match (class, def.class.opcode) {
            (StorageClass::Uniform, Op::TypeStruct) if is_block => Ok(DescriptorKind::UniformBuffer),
            (StorageClass::Uniform | StorageClass::StorageBuffer, Op::TypeStruct) => {
                Ok(DescriptorKind::StorageBuffer)
            }
            (StorageClass::UniformConstant, Op::TypeImage) => match self.literal_operand(ty, 5)? {
                2 if matches!(def.operands.get(1), Some(Operand::Dim(rspirv::spirv::Dim::DimBuffer))) => {
                    Err("storage texel buffer")
                }
                2 => Ok(DescriptorKind::StorageImage),
                _ => Err("sampled image"),
            },
            (_, Op::TypeSampledImage) => Err("combined image sampler"),
            (_, Op::TypeSampler) => Err("sampler"),
            (_, Op::TypeAccelerationStructureKHR) => Err("acceleration structure"),
            _ => Err("descriptor of an unknown type"),
        };
        let mut names = Vec::new();
        let mut block = None;
        if def.class.opcode == Op::TypeStruct {
            names.push(self.name(ty));
            // Only uniform blocks are laid out member by member on the Rust side.
            if kind == Ok(DescriptorKind::UniformBuffer) {
                block = Some(self.block(ty, true)?);
            }
        }
        names.push(var_name);
        names.retain(|n| !n.is_empty());
        Ok(Binding { set, binding, kind, names, block })
    }

    /// The layout of a block type; `std140` rounds struct alignment up to 16.
    fn block(&self, ty: u32, std140: bool) -> Result<Block, String> {
        let name = self.name(ty);
        let def = self.def(ty)?;
        if def.class.opcode != Op::TypeStruct {
            return Err(format!("block `{name}` is not a struct"));
        }
        let (size, _) = self.layout(ty, std140, None, 0)?;
        let mut members = Vec::new();
        for (i, member_ty) in def.operands.iter().enumerate() {
            let (Operand::IdRef(member_ty), Ok(i)) = (member_ty, u32::try_from(i)) else { continue };
            let member =
                self.member_names.get(&(ty, i)).filter(|n| !n.is_empty()).cloned().ok_or_else(|| {
                    format!("member {i} of block `{name}` has no name (SPIR-V without debug names?)")
                })?;
            let offset = self.member_offset(ty, i)?;
            let stride = self.member_decoration(ty, i, Decoration::MatrixStride).flatten();
            let (size, _) = self.layout(*member_ty, std140, stride, 0)?;
            members.push(Member { name: member, offset, size });
        }
        Ok(Block { name, size, members })
    }

    fn member_offset(&self, ty: u32, member: u32) -> Result<u32, String> {
        self.member_decoration(ty, member, Decoration::Offset)
            .flatten()
            .ok_or_else(|| format!("member {member} of `{}` has no Offset", self.name(ty)))
    }

    /// Size and alignment of a type in an explicitly laid out block. Sizes of arrays and
    /// matrices come from their strides in the SPIR-V; alignments follow std430 (std140:
    /// arrays and structs align to at least 16). Matrices are taken as column-major.
    fn layout(
        &self,
        ty: u32,
        std140: bool,
        matrix_stride: Option<u32>,
        depth: u32,
    ) -> Result<(u32, u32), String> {
        if depth > MAX_TYPE_DEPTH {
            return Err(format!("type %{ty} nests deeper than {MAX_TYPE_DEPTH}"));
        }
        let def = self.def(ty)?;
        let min_align = if std140 { 16 } else { 1 };
        let element = |index| {
            let inner = self.id_operand(ty, index).ok_or(format!("type %{ty} lacks its element type"))?;
            self.layout(inner, std140, matrix_stride, depth + 1)
        };
        Ok(match def.class.opcode {
            Op::TypeBool => (4, 4),
            Op::TypeInt | Op::TypeFloat => {
                let bytes = (self.literal_operand(ty, 0)? / 8).max(1);
                (bytes, bytes)
            }
            Op::TypePointer => (8, 8),
            Op::TypeVector => {
                let (size, align) = element(0)?;
                let count = self.literal_operand(ty, 1)?;
                (size.saturating_mul(count), if count == 2 { 2 * align } else { 4 * align })
            }
            Op::TypeMatrix => {
                let (column, align) = element(0)?;
                let columns = self.literal_operand(ty, 1)?;
                let align = align.max(min_align);
                let stride = matrix_stride.or(column.checked_next_multiple_of(align)).unwrap_or(u32::MAX);
                (stride.saturating_mul(columns), align)
            }
            Op::TypeArray => {
                let (_, align) = element(0)?;
                let length = self.id_operand(ty, 1).ok_or("array without a length")?;
                let length = match self.def(length)?.operands.first() {
                    Some(Operand::LiteralBit32(n)) if self.def(length)?.class.opcode == Op::Constant => *n,
                    _ => return Err(format!("array type %{ty} has no constant length")),
                };
                let stride = self
                    .decoration(ty, Decoration::ArrayStride)
                    .flatten()
                    .ok_or(format!("array type %{ty} has no ArrayStride"))?;
                (stride.saturating_mul(length), align.max(min_align))
            }
            Op::TypeRuntimeArray => (0, element(0)?.1.max(min_align)),
            Op::TypeStruct => {
                let (mut end, mut align) = (0u32, min_align);
                for (i, member) in def.operands.iter().enumerate() {
                    let (Operand::IdRef(member), Ok(i)) = (member, u32::try_from(i)) else { continue };
                    let stride = self.member_decoration(ty, i, Decoration::MatrixStride).flatten();
                    let (size, member_align) = self.layout(*member, std140, stride, depth + 1)?;
                    end = end.max(self.member_offset(ty, i)?.saturating_add(size));
                    align = align.max(member_align);
                }
                (end.checked_next_multiple_of(align).unwrap_or(u32::MAX), align)
            }
            other => return Err(format!("type %{ty} (Op{other:?}) has no explicit layout")),
        })
    }
}

/// The literal value of a decoration, if it has one.
fn literal(rest: &[Operand]) -> Option<u32> {
    match rest.first() {
        Some(Operand::LiteralBit32(v)) => Some(*v),
        _ => None,
    }
}
