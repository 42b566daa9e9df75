import numpy as np
import pytest
from egotraj_models import TrajectoryTokenizer
from hypothesis import given, settings
from hypothesis import strategies as st


def fitted(rng, n_bins=256, **kw):
    data = rng.normal(0, [0.2, 0.2, 0.3, 1, 1, 1], size=(64, 20, 6))
    return TrajectoryTokenizer(n_bins, **kw).fit(data), data


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 16, 255, 256, 1024]))
def test_roundtrip_within_half_a_bin(seed, n_bins):
    rng = np.random.default_rng(seed)
    tok = TrajectoryTokenizer(n_bins, quantiles=(0.0, 1.0)).fit(rng.normal(size=(5, 7, 6)))
    x = rng.uniform(tok.bounds[:, 0], tok.bounds[:, 1], size=(200, 6))
    ids = tok.encode(x)
    assert ids.min() >= 0 and ids.max() < n_bins and ids.dtype == np.int32
    err = np.abs(tok.decode(ids) - x)
    assert np.all(err <= tok.bin_width / 2 + 1e-12)
    assert tok.n_clipped == 0


def test_bounds_and_beyond_are_clipped_and_counted(rng):
    tok = TrajectoryTokenizer(256, bounds=np.tile([-1.0, 1.0], (6, 1)))
    x = np.array([[-1.0, 1.0, -5.0, 5.0, 0.0, 0.999999]])
    ids = tok.encode(x)
    assert ids.tolist() == [[0, 255, 0, 255, 128, 255]]
    assert tok.n_clipped == 2
    np.testing.assert_allclose(tok.decode(np.array([[0, 255, 128, 127, 1, 2]]))[0, :2],
                               [-1 + 1 / 256, 1 - 1 / 256])


def test_worked_example_from_docstring():
    tok = TrajectoryTokenizer(256, bounds=np.tile([-1.0, 1.0], (6, 1)))
    assert tok.encode(np.full(6, 0.1))[0] == 140
    assert tok.decode(np.full(6, 140))[0] == pytest.approx(0.09765625)


def test_single_and_batched_shapes(rng):
    tok, data = fitted(rng)
    assert tok.encode(data[0, 0]).shape == (6,)
    assert tok.encode(data).shape == (64, 20, 6)
    np.testing.assert_array_equal(tok.encode(data)[3], tok.encode(data[3]))


def test_fit_on_skewed_data_uses_quantiles(rng):
    x = np.zeros((1000, 6))
    x[:, 0] = rng.exponential(0.05, 1000)
    x[:5, 0] = 50.0  # outliers must not stretch the bins
    x[:, 1:] = rng.normal(size=(1000, 5))
    tok = TrajectoryTokenizer(256, quantiles=(0.01, 0.99)).fit(x)
    lo, hi = tok.bounds[0]
    assert lo == pytest.approx(np.quantile(x[:, 0], 0.01))
    assert hi == pytest.approx(np.quantile(x[:, 0], 0.99))
    assert hi < 1.0
    tok.encode(x)
    assert tok.n_clipped >= 5


def test_fit_accepts_list_of_variable_length(rng):
    tok = TrajectoryTokenizer().fit([rng.normal(size=(5, 6)), rng.normal(size=(9, 6))])
    assert tok.bounds.shape == (6, 2)


def test_constant_dimension_gets_a_valid_interval():
    x = np.zeros((10, 6))
    x[:, 0] = np.linspace(0, 1, 10)
    tok = TrajectoryTokenizer().fit(x)
    assert np.all(tok.bounds[:, 1] > tok.bounds[:, 0])
    np.testing.assert_allclose(tok.decode(tok.encode(x))[:, 1:], 0, atol=1e-6)


def test_save_load_same_ids(tmp_path, rng):
    tok, data = fitted(rng, rotation="rotvec", use_sep=True)
    tok.save(tmp_path / "tok.json")
    back = TrajectoryTokenizer.load(tmp_path / "tok.json")
    np.testing.assert_array_equal(back.encode(data), tok.encode(data))
    assert back.rotation == "rotvec" and back.use_sep and back.n_bins == 256


def test_load_rejects_other_json(tmp_path):
    (tmp_path / "x.json").write_text('{"format": "openvla"}')
    with pytest.raises(ValueError, match="not an EgoTraj trajectory tokenizer"):
        TrajectoryTokenizer.load(tmp_path / "x.json")


def test_unfitted_and_bad_input_errors():
    with pytest.raises(RuntimeError, match="call fit"):
        TrajectoryTokenizer().encode(np.zeros(6))
    tok = TrajectoryTokenizer(bounds=np.tile([-1.0, 1.0], (6, 1)))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 6\)"):
        tok.encode(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="ids must lie in"):
        tok.decode(np.full(6, 256))
    with pytest.raises(ValueError, match="high > low"):
        TrajectoryTokenizer(bounds=np.tile([1.0, -1.0], (6, 1)))


def test_rpy_and_rotvec_6d_roundtrip(rng):
    pos = rng.normal(size=(10, 3))
    rv = rng.normal(0, 0.5, (10, 3))
    for rot in ("rpy", "rotvec"):
        tok = TrajectoryTokenizer(rotation=rot)
        p, r = tok.from_6d(tok.to_6d(pos, rv))
        np.testing.assert_allclose(p, pos)
        np.testing.assert_allclose(r, rv, atol=1e-9)


# ------------------------------------------------------------------------------- HF vocabulary glue
def tiny_hf_tokenizer():
    tokenizers = pytest.importorskip("tokenizers")
    transformers = pytest.importorskip("transformers")
    from tokenizers import models, pre_tokenizers

    vocab = {"<pad>": 0, "</s>": 1, "<unk>": 2, "hello": 3, "world": 4}
    tk = tokenizers.Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    tk.pre_tokenizer = pre_tokenizers.Whitespace()
    return transformers.PreTrainedTokenizerFast(tokenizer_object=tk, pad_token="<pad>", eos_token="</s>",
                                                unk_token="<unk>")


def test_add_to_adds_new_tokens_and_roundtrips(rng):
    hf = tiny_hf_tokenizer()
    n_before = len(hf)
    tok, data = fitted(rng)
    ids = tok.add_to(hf)
    assert len(hf) == n_before + 256 + 3
    assert ids["range"] == (n_before, n_before + 256)  # half-open, after the old vocabulary
    assert hf.convert_ids_to_tokens(int(ids["bins"][7])) == "<traj_7>"
    assert tok.add_to(hf)["range"] == ids["range"]  # idempotent
    assert hf.convert_tokens_to_ids("hello") == 3  # old ids untouched
    seq = tok.to_vocab_ids(data[0])
    assert seq[0] == ids["begin"] and seq[-1] == ids["end"] and len(seq) == 20 * 6 + 2
    # text round trip through the HF tokenizer keeps the ids
    assert hf.encode(hf.decode(seq), add_special_tokens=False) == seq
    parsed = tok.parse(seq + [hf.eos_token_id])
    assert parsed.ok
    np.testing.assert_array_equal(tok.encode(parsed.trajectory), tok.encode(data[0]))


def test_parse_reports_malformed(rng):
    hf = tiny_hf_tokenizer()
    tok, data = fitted(rng, use_sep=True)
    ids = tok.add_to(hf)
    seq = tok.to_vocab_ids(data[0][:2])
    assert seq.count(ids["sep"]) == 1
    assert tok.parse(seq).ok
    assert tok.parse(seq[:-1]).reason == "missing <traj_end>"
    assert "multiple of 6" in tok.parse(seq[:-2] + [ids["end"]]).reason
    assert "non-trajectory token" in tok.parse([ids["begin"], 3, ids["end"]]).reason
    assert tok.parse([ids["begin"], ids["end"]]).reason == "no trajectory tokens"


def test_add_to_refuses_clash_with_special_tokens(rng):
    hf = tiny_hf_tokenizer()
    hf.add_special_tokens({"additional_special_tokens": ["<traj_begin>"]})
    tok, _ = fitted(rng)
    with pytest.raises(ValueError, match="clash with special tokens"):
        tok.add_to(hf)
