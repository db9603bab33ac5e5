//! Pickles below were made with the venv's CPython `pickle.dumps` (protocol 2 unless named otherwise).
use super::*;

// [1, -2, 300, 70000, -70000, 2**40, 2**70, 1.5, 'hé', b'\x00\x01', None, True, False, (1,), (1,2), (1,2,3), ()]
const SCALARS: &[u8] = b"\x80\x02\x5d\x71\x00\x28\x4b\x01\x4a\xfe\xff\xff\xff\x4d\x2c\x01\x4a\x70\x11\x01\x00\x4a\x90\xee\xfe\xff\x8a\x06\x00\x00\x00\x00\x00\x01\x8a\x09\x00\x00\x00\x00\x00\x00\x00\x00\x40\x47\x3f\xf8\x00\x00\x00\x00\x00\x00\x58\x03\x00\x00\x00\x68\xc3\xa9\x71\x01\x63\x5f\x63\x6f\x64\x65\x63\x73\x0a\x65\x6e\x63\x6f\x64\x65\x0a\x71\x02\x58\x02\x00\x00\x00\x00\x01\x71\x03\x58\x06\x00\x00\x00\x6c\x61\x74\x69\x6e\x31\x71\x04\x86\x71\x05\x52\x71\x06\x4e\x88\x89\x4b\x01\x85\x71\x07\x4b\x01\x4b\x02\x86\x71\x08\x4b\x01\x4b\x02\x4b\x03\x87\x71\x09\x29\x65\x2e";
// d = {}; od = OrderedDict(); x = [d, d]; d['k'] = od; od['z'] = 2.0  (pickled x)
const SHARED: &[u8] = b"\x80\x02\x5d\x71\x00\x28\x7d\x71\x01\x58\x01\x00\x00\x00\x6b\x71\x02\x63\x63\x6f\x6c\x6c\x65\x63\x74\x69\x6f\x6e\x73\x0a\x4f\x72\x64\x65\x72\x65\x64\x44\x69\x63\x74\x0a\x71\x03\x29\x52\x71\x04\x58\x01\x00\x00\x00\x7a\x71\x05\x47\x40\x00\x00\x00\x00\x00\x00\x00\x73\x73\x68\x01\x65\x2e";
// an instance of mypkg.mod.Foo with f.a = 1
const OBJECT: &[u8] = b"\x80\x02\x63\x6d\x79\x70\x6b\x67\x2e\x6d\x6f\x64\x0a\x46\x6f\x6f\x0a\x71\x00\x29\x81\x71\x01\x7d\x71\x02\x58\x01\x00\x00\x00\x61\x71\x03\x4b\x01\x73\x62\x2e";
// l = []; l.append(l)
const SELFREF: &[u8] = b"\x80\x02\x5d\x71\x00\x68\x00\x61\x2e";
// {'w': <persistent id ('storage', 'k7', 3)>}
const PERSID: &[u8] = b"\x80\x02\x7d\x71\x00\x58\x01\x00\x00\x00\x77\x71\x01\x58\x07\x00\x00\x00\x73\x74\x6f\x72\x61\x67\x65\x71\x02\x58\x02\x00\x00\x00\x6b\x37\x71\x03\x4b\x03\x87\x71\x04\x51\x73\x2e";
// protocol 4: {'frame': [Foo, 'xxx', {1, 2}, frozenset({3})]}
const PROTO4: &[u8] = b"\x80\x04\x95\x37\x00\x00\x00\x00\x00\x00\x00\x7d\x94\x8c\x05\x66\x72\x61\x6d\x65\x94\x5d\x94\x28\x8c\x09\x6d\x79\x70\x6b\x67\x2e\x6d\x6f\x64\x94\x8c\x03\x46\x6f\x6f\x94\x93\x94\x8c\x03\x78\x78\x78\x94\x8f\x94\x28\x4b\x01\x4b\x02\x90\x28\x4b\x03\x91\x94\x65\x73\x2e";

fn s(x: &str) -> Value {
    Value::Str(x.into())
}
fn g(m: &str, n: &str) -> Value {
    Value::Global { module: m.into(), name: n.into() }
}

#[test]
fn scalars_and_tuples() {
    let (v, used) = load(SCALARS).unwrap();
    assert_eq!(used, SCALARS.len());
    let bytes = Value::Reduce {
        func: Box::new(g("_codecs", "encode")),
        args: Box::new(Value::Tuple(vec![s("\u{0}\u{1}"), s("latin1")])),
    };
    let want = Value::List(vec![
        Value::Int(1),
        Value::Int(-2),
        Value::Int(300),
        Value::Int(70000),
        Value::Int(-70000),
        Value::Int(1 << 40),
        Value::BigInt(vec![0, 0, 0, 0, 0, 0, 0, 0, 0x40]),
        Value::Float(1.5),
        s("hé"),
        bytes,
        Value::None,
        Value::Bool(true),
        Value::Bool(false),
        Value::Tuple(vec![Value::Int(1)]),
        Value::Tuple(vec![Value::Int(1), Value::Int(2)]),
        Value::Tuple(vec![Value::Int(1), Value::Int(2), Value::Int(3)]),
        Value::Tuple(vec![]),
    ]);
    assert_eq!(v, want);
}

#[test]
fn memo_shares_objects_filled_later() {
    // Both list items are the same dict, pickled once and fetched from the memo after it was filled.
    let (v, _) = load(SHARED).unwrap();
    let inner = Value::Dict(vec![(s("k"), Value::Dict(vec![(s("z"), Value::Float(2.0))]))]);
    assert_eq!(v, Value::List(vec![inner.clone(), inner]));
}

#[test]
fn unknown_class_instance_is_represented() {
    let (v, _) = load(OBJECT).unwrap();
    let Value::Build { obj, state } = v else { panic!("want Build, got {v:?}") };
    let Value::NewObj { cls, args, .. } = *obj else { panic!("want NewObj") };
    assert!(cls.is_global("mypkg.mod", "Foo"));
    assert_eq!(*args, Value::Tuple(vec![]));
    assert_eq!(state.get("a"), Some(&Value::Int(1)));
}

#[test]
fn persistent_ids_are_kept() {
    let (v, _) = load(PERSID).unwrap();
    let pid = Value::Tuple(vec![s("storage"), s("k7"), Value::Int(3)]);
    assert_eq!(v.get("w"), Some(&Value::Persistent(Box::new(pid))));
}

#[test]
fn protocol4_frames_stack_global_sets() {
    let (v, used) = load(PROTO4).unwrap();
    assert_eq!(used, PROTO4.len());
    let want = Value::List(vec![
        g("mypkg.mod", "Foo"),
        s("xxx"),
        Value::Set(vec![Value::Int(1), Value::Int(2)]),
        Value::Set(vec![Value::Int(3)]),
    ]);
    assert_eq!(v.get("frame"), Some(&want));
}

#[test]
fn back_to_back_pickles() {
    let mut two = SCALARS.to_vec();
    two.extend_from_slice(PERSID);
    let (_, n) = load(&two).unwrap();
    let (v, m) = load(&two[n..]).unwrap();
    assert_eq!(n + m, two.len());
    assert!(v.get("w").is_some());
}

#[test]
fn self_reference_is_an_error() {
    let e = load(SELFREF).unwrap_err();
    assert_eq!(e.problem, Problem::TooDeep, "{e}");
}

#[test]
fn every_truncation_is_an_error() {
    for data in [SCALARS, SHARED, OBJECT, PERSID, PROTO4] {
        for n in 0..data.len() {
            assert!(load(&data[..n]).is_err(), "prefix of {n} bytes parsed");
        }
    }
}

#[test]
fn bad_input_gives_errors_not_panics() {
    // Deterministic byte mutations of real pickles: any result is fine, a panic is not.
    let mut x: u64 = 0x9e3779b97f4a7c15;
    for data in [SCALARS, SHARED, OBJECT, PERSID, PROTO4] {
        for _ in 0..3000 {
            let mut d = data.to_vec();
            for _ in 0..3 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let i = (x as usize) % d.len();
                d[i] = (x >> 32) as u8;
            }
            let _ = load(&d);
        }
    }
    // A length field claiming 4 GiB must not allocate it.
    assert!(load(b"\x80\x02X\xff\xff\xff\xff").is_err());
    assert!(load(b"\x80\x02\x8d\xff\xff\xff\xff\xff\xff\xff\xff").is_err());
    // Popping below a MARK, and a MARK that is never closed.
    assert!(load(b"\x80\x02K\x01(R.").is_err());
    assert!(load(b"\x80\x02(K\x01.").is_ok_and(|(v, _)| v == Value::Int(1)));
    assert!(load(b"\x80\x02.").is_err());
    assert!(load(b"\x80\x07N.").is_err());
    assert_eq!(load(b"\xffN.").unwrap_err().problem, Problem::UnknownOpcode(0xff));
}

#[test]
fn memo_fan_out_is_bounded() {
    // l0 = [], l1 = [l0]*2, ... , l60: 2^60 nodes if expanded naively.
    let mut p = b"\x80\x02]q\x00".to_vec();
    for i in 0..60u8 {
        p.extend_from_slice(&[b'(', b'h', i, b'h', i, b'l', b'q', i + 1]);
    }
    p.push(b'.');
    let e = load(&p).unwrap_err();
    assert_eq!(e.problem, Problem::TooWide, "{e}");
}
