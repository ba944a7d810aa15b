from mtirl.testing import check_algorithm, check_suite


def test_grid4_conforms():
    check_suite("grid4")


def test_gail_gp_conforms_on_grid4_and_grid2():
    check_algorithm("gail-gp", suite="grid4")
    check_algorithm("gail-gp", suite="grid2")
