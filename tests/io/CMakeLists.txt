flatvpr_optional_test(NAME io_npy_test SOURCES npy_test.cc LIBS flatvpr::io)
flatvpr_optional_test(NAME io_csv_test SOURCES csv_test.cc LIBS flatvpr::io)
flatvpr_optional_test(NAME io_nclt_test SOURCES nclt_test.cc LIBS flatvpr::io)
flatvpr_optional_test(NAME io_world_folder_test SOURCES world_folder_test.cc LIBS flatvpr::io flatvpr::sim)
