"""``eva_ros model-info`` prints the paper's figures."""

from eva_ros.models import info


def test_model_info_prints_params_and_flops(capsys):
    assert info.main([]) == 0
    out = capsys.readouterr().out
    assert 'evs-50Hz' in out and '278,015' in out and '0.190' in out
    assert 'fusion-50Hz' in out and '557,707' in out and '+106%' in out


def test_model_info_reports_a_bad_checkpoint(tmp_path, capsys):
    assert info.main([str(tmp_path / 'nope.pt')]) == 2
    assert 'does not exist' in capsys.readouterr().err
