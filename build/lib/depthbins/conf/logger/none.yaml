# no experiment tracker (plots go to <run dir>/plots)
