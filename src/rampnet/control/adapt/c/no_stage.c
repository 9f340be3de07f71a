/* last_layer_step.c's rn_stage for a model with no symbolic step: the prediction is the
   numeric part c alone (rn_stage is then never called) */
int rn_stage(const double **arg, double **res, long long *iw, double *w, int mem)
{
    (void)arg; (void)res; (void)iw; (void)w; (void)mem;
    return 0;
}

int rn_stage_work(long long *sz_arg, long long *sz_res, long long *sz_iw, long long *sz_w)
{
    *sz_arg = 2; *sz_res = 1; *sz_iw = 0; *sz_w = 0;
    return 0;
}
