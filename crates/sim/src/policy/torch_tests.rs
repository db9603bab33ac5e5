use super::*;

fn assets() -> PathBuf {
    std::env::var_os("CASSETTE_ASSETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/assets")))
}
fn apex_path(name: &str) -> PathBuf {
    assets().join("policies/apex").join(name)
}
const APEX: &str = "nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2.actor.pt";
const RETRAIN: &str = "5k_retrain.actor.pt";
const RR: &str = "policies/roadrunner/LocomotionEnv-10-27-17-03.actor.pt";

// Made with the venv's numpy 2 and pickle.dumps at protocols 2 and 3.
// {'obs_mean': float32 [1.5, -2, 3], 'm': float64 [[1,2,3],[4,5,6]] in Fortran order, 's': float64(0.25)}
const NUMPY2: &[u8] = b"\x80\x02\x7d\x71\x00\x28\x58\x08\x00\x00\x00\x6f\x62\x73\x5f\x6d\x65\x61\x6e\x71\x01\x63\x6e\x75\x6d\x70\x79\x2e\x5f\x63\x6f\x72\x65\x2e\x6d\x75\x6c\x74\x69\x61\x72\x72\x61\x79\x0a\x5f\x72\x65\x63\x6f\x6e\x73\x74\x72\x75\x63\x74\x0a\x71\x02\x63\x6e\x75\x6d\x70\x79\x0a\x6e\x64\x61\x72\x72\x61\x79\x0a\x71\x03\x4b\x00\x85\x71\x04\x63\x5f\x63\x6f\x64\x65\x63\x73\x0a\x65\x6e\x63\x6f\x64\x65\x0a\x71\x05\x58\x01\x00\x00\x00\x62\x71\x06\x58\x06\x00\x00\x00\x6c\x61\x74\x69\x6e\x31\x71\x07\x86\x71\x08\x52\x71\x09\x87\x71\x0a\x52\x71\x0b\x28\x4b\x01\x4b\x03\x85\x71\x0c\x63\x6e\x75\x6d\x70\x79\x0a\x64\x74\x79\x70\x65\x0a\x71\x0d\x58\x02\x00\x00\x00\x66\x34\x71\x0e\x89\x88\x87\x71\x0f\x52\x71\x10\x28\x4b\x03\x58\x01\x00\x00\x00\x3c\x71\x11\x4e\x4e\x4e\x4a\xff\xff\xff\xff\x4a\xff\xff\xff\xff\x4b\x00\x74\x71\x12\x62\x89\x68\x05\x58\x0e\x00\x00\x00\x00\x00\xc3\x80\x3f\x00\x00\x00\xc3\x80\x00\x00\x40\x40\x71\x13\x68\x07\x86\x71\x14\x52\x71\x15\x74\x71\x16\x62\x58\x01\x00\x00\x00\x6d\x71\x17\x68\x02\x68\x03\x4b\x00\x85\x71\x18\x68\x09\x87\x71\x19\x52\x71\x1a\x28\x4b\x01\x4b\x02\x4b\x03\x86\x71\x1b\x68\x0d\x58\x02\x00\x00\x00\x66\x38\x71\x1c\x89\x88\x87\x71\x1d\x52\x71\x1e\x28\x4b\x03\x68\x11\x4e\x4e\x4e\x4a\xff\xff\xff\xff\x4a\xff\xff\xff\xff\x4b\x00\x74\x71\x1f\x62\x88\x68\x05\x58\x31\x00\x00\x00\x00\x00\x00\x00\x00\x00\xc3\xb0\x3f\x00\x00\x00\x00\x00\x00\x10\x40\x00\x00\x00\x00\x00\x00\x00\x40\x00\x00\x00\x00\x00\x00\x14\x40\x00\x00\x00\x00\x00\x00\x08\x40\x00\x00\x00\x00\x00\x00\x18\x40\x71\x20\x68\x07\x86\x71\x21\x52\x71\x22\x74\x71\x23\x62\x58\x01\x00\x00\x00\x73\x71\x24\x63\x6e\x75\x6d\x70\x79\x2e\x5f\x63\x6f\x72\x65\x2e\x6d\x75\x6c\x74\x69\x61\x72\x72\x61\x79\x0a\x73\x63\x61\x6c\x61\x72\x0a\x71\x25\x68\x1e\x68\x05\x58\x09\x00\x00\x00\x00\x00\x00\x00\x00\x00\xc3\x90\x3f\x71\x26\x68\x07\x86\x71\x27\x52\x71\x28\x86\x71\x29\x52\x71\x2a\x75\x2e";
const NUMPY3: &[u8] = b"\x80\x03\x7d\x71\x00\x28\x58\x08\x00\x00\x00\x6f\x62\x73\x5f\x6d\x65\x61\x6e\x71\x01\x63\x6e\x75\x6d\x70\x79\x2e\x5f\x63\x6f\x72\x65\x2e\x6d\x75\x6c\x74\x69\x61\x72\x72\x61\x79\x0a\x5f\x72\x65\x63\x6f\x6e\x73\x74\x72\x75\x63\x74\x0a\x71\x02\x63\x6e\x75\x6d\x70\x79\x0a\x6e\x64\x61\x72\x72\x61\x79\x0a\x71\x03\x4b\x00\x85\x71\x04\x43\x01\x62\x71\x05\x87\x71\x06\x52\x71\x07\x28\x4b\x01\x4b\x03\x85\x71\x08\x63\x6e\x75\x6d\x70\x79\x0a\x64\x74\x79\x70\x65\x0a\x71\x09\x58\x02\x00\x00\x00\x66\x34\x71\x0a\x89\x88\x87\x71\x0b\x52\x71\x0c\x28\x4b\x03\x58\x01\x00\x00\x00\x3c\x71\x0d\x4e\x4e\x4e\x4a\xff\xff\xff\xff\x4a\xff\xff\xff\xff\x4b\x00\x74\x71\x0e\x62\x89\x43\x0c\x00\x00\xc0\x3f\x00\x00\x00\xc0\x00\x00\x40\x40\x71\x0f\x74\x71\x10\x62\x58\x01\x00\x00\x00\x6d\x71\x11\x68\x02\x68\x03\x4b\x00\x85\x71\x12\x68\x05\x87\x71\x13\x52\x71\x14\x28\x4b\x01\x4b\x02\x4b\x03\x86\x71\x15\x68\x09\x58\x02\x00\x00\x00\x66\x38\x71\x16\x89\x88\x87\x71\x17\x52\x71\x18\x28\x4b\x03\x68\x0d\x4e\x4e\x4e\x4a\xff\xff\xff\xff\x4a\xff\xff\xff\xff\x4b\x00\x74\x71\x19\x62\x88\x43\x30\x00\x00\x00\x00\x00\x00\xf0\x3f\x00\x00\x00\x00\x00\x00\x10\x40\x00\x00\x00\x00\x00\x00\x00\x40\x00\x00\x00\x00\x00\x00\x14\x40\x00\x00\x00\x00\x00\x00\x08\x40\x00\x00\x00\x00\x00\x00\x18\x40\x71\x1a\x74\x71\x1b\x62\x58\x01\x00\x00\x00\x73\x71\x1c\x63\x6e\x75\x6d\x70\x79\x2e\x5f\x63\x6f\x72\x65\x2e\x6d\x75\x6c\x74\x69\x61\x72\x72\x61\x79\x0a\x73\x63\x61\x6c\x61\x72\x0a\x71\x1d\x68\x18\x43\x08\x00\x00\x00\x00\x00\x00\xd0\x3f\x71\x1e\x86\x71\x1f\x52\x71\x20\x75\x2e";

fn shapes(f: &TorchFile) -> Vec<(String, Vec<usize>)> {
    f.tensors().iter().map(|(n, t)| (n.clone(), t.shape.clone())).collect()
}

#[test]
fn legacy_apex_module_files() {
    for name in [APEX, RETRAIN] {
        let f = TorchFile::open(apex_path(name)).unwrap();
        assert_eq!(f.format, TorchFormat::Legacy);
        let want: Vec<(String, Vec<usize>)> = [
            ("actor_layers.0.weight", vec![256, 49]),
            ("actor_layers.0.bias", vec![256]),
            ("actor_layers.1.weight", vec![256, 256]),
            ("actor_layers.1.bias", vec![256]),
            ("means.weight", vec![10, 256]),
            ("means.bias", vec![10]),
            ("welford_state_mean", vec![1]),
            ("welford_state_mean_diff", vec![1]),
            ("fixed_std", vec![]),
            ("obs_std", vec![49]),
            ("obs_mean", vec![49]),
        ]
        .into_iter()
        .map(|(n, s)| (n.to_string(), s))
        .collect();
        assert_eq!(shapes(&f), want, "{name}");
        // Attributes stay readable from the module state.
        let Value::Build { state, .. } = &f.root else { panic!("module is not a BUILD") };
        assert_eq!(state.get("action_dim"), Some(&Value::Int(10)));
        assert!(f.require("obs_std").unwrap().data.iter().all(|s| *s > 0.0));
    }
}

#[test]
fn zip_roadrunner_state_dict() {
    let f = TorchFile::open(assets().join(RR)).unwrap();
    assert_eq!(f.format, TorchFormat::Zip);
    assert_eq!(f.root.get("obs_dim"), Some(&Value::Int(38)));
    assert_eq!(f.require_shape("lstm.weight_ih_l0", &[256, 38]).unwrap().data.len(), 256 * 38);
    f.require_shape("lstm.weight_hh_l1", &[256, 64]).unwrap();
    f.require_shape("means.bias", &[10]).unwrap();
    assert_eq!(f.require_shape("std", &[]).unwrap().data, vec![0.13]);
    assert_eq!(f.require("welford_state_mean_diff").unwrap().data, vec![1.0]);
    let e = f.require("nope").unwrap_err().to_string();
    assert!(e.contains("lstm.weight_ih_l0") && e.contains("nope"), "{e}");
}

#[test]
fn numpy_arrays_and_scalars() {
    for p in [NUMPY2, NUMPY3] {
        let (v, _) = pickle::load(p).unwrap();
        let mut out = Vec::new();
        Walker { path: Path::new("x"), storages: &HashMap::new(), out: &mut out }.walk(&v, "", 0).unwrap();
        let t: HashMap<String, Tensor> = out.into_iter().collect();
        assert_eq!(t["obs_mean"], Tensor { shape: vec![3], data: vec![1.5, -2.0, 3.0] });
        assert_eq!(t["m"], Tensor { shape: vec![2, 3], data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0] });
        assert_eq!(t["s"], Tensor { shape: vec![], data: vec![0.25] });
    }
}

#[test]
fn strided_views_and_bounds() {
    let bytes: Vec<u8> = (0..12).flat_map(|i| (i as f32).to_le_bytes()).collect();
    // A transposed 3x2 view of a 2x3 block starting at element 2.
    assert_eq!(gather(&bytes, DType::F32, 2, &[3, 2], &[1, 3]).unwrap(), vec![2.0, 5.0, 3.0, 6.0, 4.0, 7.0]);
    // Broadcast (stride 0) and an empty tensor.
    assert_eq!(gather(&bytes, DType::F32, 11, &[2, 2], &[0, 0]).unwrap(), vec![11.0; 4]);
    assert_eq!(gather(&bytes, DType::F32, 50, &[0, 3], &[3, 1]).unwrap(), Vec::<f32>::new());
    assert!(gather(&bytes, DType::F32, 1, &[3, 4], &[4, 1]).is_err());
    assert!(gather(&bytes, DType::F32, 0, &[1 << 40, 1 << 40], &[1, 1]).is_err());
    assert!(gather(&bytes, DType::F32, usize::MAX, &[2], &[1]).is_err());
    assert_eq!(f16_to_f32(0x3c00), 1.0);
    assert_eq!(f16_to_f32(0xc000), -2.0);
}

#[test]
fn truncated_files_are_errors() {
    for path in [apex_path(APEX), assets().join(RR)] {
        let bytes = std::fs::read(&path).unwrap();
        // Every cut inside the pickles, then a spread of cuts through the storages.
        let cuts = (0..3000).chain((3000..bytes.len()).step_by(997));
        for n in cuts {
            let e = TorchFile::from_bytes(&path, &bytes[..n]);
            assert!(e.is_err(), "{} cut at {n} loaded", path.display());
        }
    }
}

#[test]
fn corrupted_files_give_errors_not_panics() {
    let bytes = std::fs::read(apex_path(APEX)).unwrap();
    let mut x: u64 = 12345;
    for _ in 0..300 {
        let mut d = bytes[..2700].to_vec();
        for _ in 0..4 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let i = (x as usize) % d.len();
            d[i] = (x >> 40) as u8;
        }
        d.extend_from_slice(&bytes[2700..]);
        let _ = TorchFile::from_bytes(Path::new("fuzz.pt"), &d);
    }
}

#[test]
fn non_torch_files_are_named() {
    let p = Path::new("notes.txt");
    let e = TorchFile::from_bytes(p, b"hello world").unwrap_err().to_string();
    assert!(e.contains("notes.txt") && e.contains("not a PyTorch file"), "{e}");
    // A plain pickle is not a legacy torch file.
    let e = TorchFile::from_bytes(p, b"\x80\x02K\x01.").unwrap_err().to_string();
    assert!(e.contains("magic number"), "{e}");
    // A zip archive without data.pkl.
    let mut buf = std::io::Cursor::new(Vec::new());
    let mut w = zip::ZipWriter::new(&mut buf);
    w.start_file("readme.txt", zip::write::SimpleFileOptions::default()).unwrap();
    std::io::Write::write_all(&mut w, b"hi").unwrap();
    w.finish().unwrap();
    let e = TorchFile::from_bytes(p, buf.get_ref()).unwrap_err().to_string();
    assert!(e.contains("no data.pkl"), "{e}");
    assert!(TorchFile::from_bytes(p, b"").is_err());
    assert!(TorchFile::open("/nonexistent/x.pt").unwrap_err().to_string().contains("/nonexistent/x.pt"));
}
